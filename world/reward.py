"""The per-drone reward of the paper: R = R_new + R_fire - R_overlap - R_collision - R_edge."""

from __future__ import annotations

import numpy as np

from emberswarm.config import RewardConfig


def reward(cfg: RewardConfig, newly_seen: np.ndarray, already_seen: np.ndarray, fire_contact: np.ndarray,
           near_drone: np.ndarray, edge: np.ndarray) -> np.ndarray:
    """All inputs are per drone: counts of newly / already seen cells in the reward window, and
    booleans for fire detected or suppressed, another drone within collision_radius, and crossing
    or standing on the boundary band.  float32 (D,)."""
    r = (cfg.r_new * newly_seen + cfg.r_fire * fire_contact - cfg.r_overlap * already_seen
         - cfg.r_collision * near_drone - cfg.r_edge * edge)
    return r.astype(np.float32)
