"""The dual-pheromone heuristic of Eq. 2-3, vectorised over drones.

S(c) = cov_sign*W_cov*rho_cov(c) + W_fire*rho_fire(c) - W_sep*f_sep(c) + H_new*N_new(c) + H_old*N_old(c)

The paper prints +W_cov although it calls rho_cov repulsive; we repel (cov_sign = -1) by default and
keep the printed sign one config switch away.  N_new / N_old count never-seen / seen cells in the window
of radius heuristic.count_radius centred on candidate c (the paper's 5x5 patch at radius 2; cells off the
grid count as seen); the world counts N_new (world.sensing.new_cell_counts) and sends it with the
observation, since a footprint wider than the 7x7 window needs seen cells beyond it.
f_sep = max(0, 1 - d_min^2/near_safe) with d_min the distance from c to the nearest other drone.  A tiny
per-drone random term breaks ties.
"""

from __future__ import annotations

import numpy as np

from core.actions import MOVE_DX, MOVE_DY, N_MOVES, Actions
from core.config import Config
from core.counter_rng import drone_uniforms
from core.observation import RHO_QUANTUM, WINDOW, Observations

from .policy import STREAM_HEURISTIC, drop_decision

_C = WINDOW // 2  # centre of the 7x7 sensing window


def _dist2_table() -> np.ndarray:
    """(8, 49) squared distance from each candidate cell to each cell of the 7x7 window."""
    r = np.arange(WINDOW) - _C
    dy, dx = np.meshgrid(r, r, indexing="ij")
    return ((dx.reshape(1, -1) - MOVE_DX[:N_MOVES, None]) ** 2
            + (dy.reshape(1, -1) - MOVE_DY[:N_MOVES, None]) ** 2).astype(np.float64)


DIST2 = _dist2_table()
RHO_ROW = 2 + MOVE_DY[:N_MOVES]  # candidate cells inside the 5x5 rho patch
RHO_COL = 2 + MOVE_DX[:N_MOVES]


def nearest_drone_d2(drones: np.ndarray) -> np.ndarray:
    """(M, 8) squared distance from each candidate cell to the nearest other drone in the 7x7 window ``drones``
    (M, 7, 7) bool, inf where none is.  Only the rows that see a drone (a fifth of them in a training episode)
    take the (8, 49) minimum; it is exact, so the others are simply inf."""
    others = drones.reshape(len(drones), WINDOW * WINDOW)
    near = np.flatnonzero(others.any(axis=1))
    d2 = np.full((len(drones), N_MOVES), np.inf)
    if near.size:
        d2[near] = np.where(others[near, None, :], DIST2[None], np.inf).min(axis=2)
    return d2


def scores(obs: Observations, cfg: Config, noise: np.ndarray | None = None) -> np.ndarray:
    """(M, 8) heuristic scores of the 8 Moore moves; moves off the grid score -inf."""
    h = cfg.heuristic
    rho_fire = obs.rho_fire[:, RHO_ROW, RHO_COL] * RHO_QUANTUM
    rho_cov = obs.rho_cov[:, RHO_ROW, RHO_COL] * RHO_QUANTUM
    n_new = obs.n_new
    n_old = (2 * h.count_radius + 1) ** 2 - n_new
    d2 = nearest_drone_d2(obs.drones)
    f_sep = np.maximum(0.0, 1.0 - d2 / h.near_safe)
    s = (h.cov_sign * h.w_cov * rho_cov + h.w_fire * rho_fire - h.w_sep * f_sep
         + h.h_new * n_new + h.h_old * n_old)
    if noise is not None:
        s = s + h.tie_noise * noise
    tx = obs.x[:, None] + MOVE_DX[None, :N_MOVES]
    ty = obs.y[:, None] + MOVE_DY[None, :N_MOVES]
    off = (tx < 0) | (tx >= obs.grid) | (ty < 0) | (ty >= obs.grid)
    return np.where(off, -np.inf, s)


def heuristic_scores(obs: Observations, cfg: Config, seed: int | np.ndarray) -> np.ndarray:
    """(M, 8) scores the heuristic acts on in the episode of ``seed``: :func:`scores` with each drone's
    counter-based tie-break (the same numbers in-process and in a drone process)."""
    return scores(obs, cfg, drone_uniforms(seed, obs.drone_id, obs.tick, N_MOVES, STREAM_HEURISTIC))


class HeuristicPolicy:
    name = "heuristic"

    def __init__(self, cfg: Config):
        self.cfg = cfg

    def act(self, obs: Observations, seed: int | np.ndarray) -> Actions:
        move = np.argmax(heuristic_scores(obs, self.cfg, seed), axis=1).astype(np.int64)
        return Actions(move, drop_decision(obs, self.cfg.drones.suppress_radius))

    def reset(self) -> None:
        pass
