"""The per-drone reward of the paper: R = R_new + R_fire - R_overlap - R_collision - R_edge.

``reward.kind`` names the reading of R_fire, the one term whose wording allows two:
- ``paper``: r_fire once per tick in which the drone detects or suppresses fire (Table 1, "reward for
  detecting fire 0.1");
- ``extinguished``: r_fire per burning cell the drone's own drop put out (a cell inside the windows of two
  drones that drop in one tick pays both).  It pays for what lowers the burned area, not for hovering near it.
- ``team``: each drone is charged ``r_ignite`` per cell that newly ignited this tick, the swarm's new cells
  divided among the live drones (``team_scope = global``) or those within Chebyshev ``team_radius`` of the
  drone (``local``, a difference reward); the paper's terms are added, scaled by ``shaping``.  It charges what
  the mission is judged on, the burned area, instead of the exploration that R_new pays for.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from core.config import RewardConfig


def reward(cfg: RewardConfig, newly_seen: np.ndarray, already_seen: np.ndarray, fire_contact: np.ndarray,
           near_drone: np.ndarray, edge: np.ndarray, put_out: np.ndarray | None = None,
           charged: np.ndarray | None = None) -> np.ndarray:
    """All inputs are per drone: counts of newly / already seen cells in the reward window, booleans for
    fire detected or suppressed, another drone within collision_radius, and crossing or standing on the
    boundary band, the count of burning cells its drop put out (``extinguished`` only) and the newly ignited
    cells it is charged (``team`` only, :func:`team_charge`).  float32 (D,)."""
    if cfg.kind == "team":
        if charged is None:
            raise ValueError("reward.kind = 'team' needs the per-drone charged cells (team_charge)")
        paper = reward(dataclasses.replace(cfg, kind="paper"), newly_seen, already_seen, fire_contact, near_drone, edge)
        return (cfg.shaping * paper - cfg.r_ignite * charged).astype(np.float32)
    if cfg.kind == "extinguished":
        if put_out is None:
            raise ValueError("reward.kind = 'extinguished' needs the per-drone count of extinguished cells")
        fire_term = cfg.r_fire * put_out
    else:
        fire_term = cfg.r_fire * fire_contact
    r = (cfg.r_new * newly_seen + fire_term - cfg.r_overlap * already_seen
         - cfg.r_collision * near_drone - cfg.r_edge * edge)
    return r.astype(np.float32)


TERMS = {"new": "r_new", "fire": "r_fire", "overlap": "r_overlap", "collision": "r_collision", "edge": "r_edge",
         "ignite": "r_ignite"}  # each term of R and the coefficient that scales it


def reward_terms(cfg: RewardConfig, inputs: dict) -> dict[str, np.ndarray]:
    """R split into its terms (signed, per drone; float32 (D,) each): each is :func:`reward` with every other
    coefficient 0, so they add up to it (to float32 rounding).  ``inputs`` are :func:`reward`'s keyword
    arguments (world.step's ``StepEvents.reward_inputs``)."""
    off = dict.fromkeys(TERMS.values(), 0.0)
    return {name: reward(dataclasses.replace(cfg, **{**off, coef: getattr(cfg, coef)}), **inputs)
            for name, coef in TERMS.items()}


def team_charge(cfg: RewardConfig, ignited: np.ndarray, x: np.ndarray, y: np.ndarray, alive: np.ndarray,
                grid: int) -> np.ndarray:
    """Newly ignited cells charged to each drone (float64 (D,)): ``ignited`` holds their flat indices.

    ``global``: every live drone is charged len(ignited) / live drones, so the charges add up to the
    swarm's new cells.  ``local``: each live drone is charged the new cells within Chebyshev distance
    ``team_radius`` of its cell.  Lost drones are charged nothing."""
    charged = np.zeros(x.shape[0], dtype=np.float64)
    live = int(np.count_nonzero(alive))
    if ignited.size == 0 or live == 0:
        return charged
    if cfg.team_scope == "global":
        charged[alive] = ignited.size / live
        return charged
    iy, ix = np.divmod(ignited, grid)
    near = ((np.abs(x[:, None] - ix[None, :]) <= cfg.team_radius)
            & (np.abs(y[:, None] - iy[None, :]) <= cfg.team_radius))
    charged[alive] = near[alive].sum(axis=1)
    return charged
