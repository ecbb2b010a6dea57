"""What drones sense: the seen map, fire detection, and each drone's local observation."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import fire
from .observation import ENERGY_QUANTUM, PATCH, WINDOW, Observations, quantise_rho
from .state import WorldState
from .windows import gather, inner, window_index

SENSE_RADIUS = WINDOW // 2
PATCH_RADIUS = PATCH // 2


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
        energy=np.rint(np.clip(state.battery[idx], 0, 1) / ENERGY_QUANTUM).astype(np.int64),
        cooldown=state.cooldown[idx].copy(), mode=state.mode[idx].copy(),
        reward=state.reward[idx].copy())
