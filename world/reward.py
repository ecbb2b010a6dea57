"""The per-drone reward of the paper: R = R_new + R_fire - R_overlap - R_collision - R_edge.

``reward.kind`` names the reading of R_fire, the one term whose wording allows two:
- ``paper``: r_fire once per tick in which the drone detects or suppresses fire (Table 1, "reward for
  detecting fire 0.1");
- ``extinguished``: r_fire per burning cell the drone's own drop put out (a cell inside the windows of two
  drones that drop in one tick pays both).  It pays for what lowers the burned area, not for hovering near it.
"""

from __future__ import annotations

import numpy as np

from core.config import RewardConfig


def reward(cfg: RewardConfig, newly_seen: np.ndarray, already_seen: np.ndarray, fire_contact: np.ndarray,
           near_drone: np.ndarray, edge: np.ndarray, put_out: np.ndarray | None = None) -> np.ndarray:
    """All inputs are per drone: counts of newly / already seen cells in the reward window, booleans for
    fire detected or suppressed, another drone within collision_radius, and crossing or standing on the
    boundary band, and the count of burning cells its drop put out (``extinguished`` only).  float32 (D,)."""
    if cfg.kind == "extinguished":
        if put_out is None:
            raise ValueError("reward.kind = 'extinguished' needs the per-drone count of extinguished cells")
        fire_term = cfg.r_fire * put_out
    else:
        fire_term = cfg.r_fire * fire_contact
    r = (cfg.r_new * newly_seen + fire_term - cfg.r_overlap * already_seen
         - cfg.r_collision * near_drone - cfg.r_edge * edge)
    return r.astype(np.float32)
