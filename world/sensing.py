"""What drones sense: the seen map, fire detection, and each drone's local observation."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from core.actions import MOVE_DX, MOVE_DY, N_MOVES
from core.observation import ENERGY_QUANTUM, PATCH_RADIUS, WINDOW, Observations, quantise_rho
from core.windows import gather, inner, window_index

from . import fire
from .state import WorldState

SENSE_RADIUS = WINDOW // 2


def drones_in_windows(state: WorldState, flat: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(M, k, k) bool: other live drones inside each window, read off an occupancy grid through the
    windows already computed for sensing.  Drones hold distinct cells (occupancy)."""
    occupied = np.zeros(state.grid * state.grid, dtype=bool)
    occupied[(state.y * state.grid + state.x)[state.alive]] = True
    mask = occupied[flat] & valid
    c = flat.shape[-1] // 2
    mask[:, c, c] = False
    return mask


@lru_cache(maxsize=8)
def detect_mask(radius: int) -> np.ndarray:
    """(7, 7) bool: the cells of the sensing window within the detection radius (Chebyshev)."""
    r = np.abs(np.arange(WINDOW) - SENSE_RADIUS)
    return np.maximum(r[:, None], r[None, :]) <= radius


def new_cell_counts(seen: np.ndarray, x: np.ndarray, y: np.ndarray, radius: int) -> np.ndarray:
    """(M, 8) int64: N_new of Eq. 2, the never-seen cells in the (2r+1)^2 window centred on each of the 8
    candidate cells around each drone.  Cells off the grid count as seen (nothing to discover there)."""
    n = seen.shape[0]
    flat, valid = window_index(x, y, radius + 1, n)
    unseen = ~gather(seen, flat, valid, True)
    # One matrix product sums all 8 windows; exact: 0/1 terms, counts far below float32's 2^24.
    counts = unseen.reshape(x.shape[0], (2 * radius + 3) ** 2).astype(np.float32) @ _count_windows(radius)
    return counts.astype(np.int64)


@lru_cache(maxsize=8)
def _count_windows(radius: int) -> np.ndarray:
    """((2r+3)^2, 8) float32 0/1: column k marks the count window of move k in the drone's (2r+3)-window."""
    side, big = 2 * radius + 1, 2 * radius + 3
    out = np.zeros((N_MOVES, big, big), dtype=np.float32)
    for k in range(N_MOVES):
        r0, c0 = 1 + MOVE_DY[k], 1 + MOVE_DX[k]
        out[k, r0:r0 + side, c0:c0 + side] = 1
    return out.reshape(N_MOVES, -1).T.copy()


def observe(state: WorldState, drones: np.ndarray | None = None) -> Observations:
    """Local observations of the given drones (default: all), as they would travel on the wire."""
    idx = np.arange(state.n_drones) if drones is None else np.asarray(drones)
    n = state.grid
    x, y = state.x[idx], state.y[idx]
    flat, valid = window_index(x, y, SENSE_RADIUS, n)
    pflat, pvalid = inner(flat, PATCH_RADIUS), inner(valid, PATCH_RADIUS)
    drones_mask = drones_in_windows(state, flat, valid)
    return Observations(
        tick=state.tick, grid=n, drone_id=idx.astype(np.int64) + 1, x=x.copy(), y=y.copy(),
        rho_fire=quantise_rho(gather(state.rho_fire, pflat, pvalid, 0.0)),
        rho_cov=quantise_rho(gather(state.rho_cov, pflat, pvalid, 0.0)),
        seen=gather(state.seen, flat, valid, True),
        burning=(gather(state.cells, flat, valid, fire.EMPTY) == fire.BURNING)
        & detect_mask(state.static.cfg.drones.detect_radius),
        drones=drones_mask,
        payload=state.payload[idx].copy(),
        energy=np.rint(np.minimum(np.maximum(state.battery[idx], 0.0), 1.0) / ENERGY_QUANTUM).astype(np.int64),
        cooldown=state.cooldown[idx].copy(), mode=state.mode[idx].copy(),
        reward=state.reward[idx].copy(),
        n_new=new_cell_counts(state.seen, x, y, state.static.cfg.heuristic.count_radius))
