"""What drones sense: the seen map, fire detection, and each drone's local observation."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from core.actions import MOVE_DX, MOVE_DY, N_MOVES
from core.observation import ENERGY_QUANTUM, PATCH_RADIUS, RHO_QUANTUM, WINDOW, Observations, quantise_rho
from core.pheromone import compiled_kernels
from core.windows import gather, inner, world_window_index

from . import fire
from .state import WorldState
from .worlds import Worlds

SENSE_RADIUS = WINDOW // 2


def occupancy(w: Worlds) -> np.ndarray:
    """(B * N * N,) bool: the cells of the stack's live drones (flat in its flattened grids)."""
    n = w.grid
    occupied = np.zeros(w.size * n * n, dtype=bool)
    cells = (w.y * n + w.x).reshape(-1)
    offset = w.cell_offset()
    if offset is not None:
        cells = cells + offset
    occupied[cells[w.alive.reshape(-1)]] = True
    return occupied


def drones_in_windows(w: Worlds, flat: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(M, k, k) bool: other live drones inside each window (``flat``: indices into the stack's flattened
    grids), read off an occupancy grid through the windows already computed for sensing.  Drones hold
    distinct cells (occupancy)."""
    mask = occupancy(w)[flat] & valid
    c = flat.shape[-1] // 2
    mask[:, c, c] = False
    return mask


@lru_cache(maxsize=8)
def detect_mask(radius: int) -> np.ndarray:
    """(7, 7) bool: the cells of the sensing window within the detection radius (Chebyshev)."""
    r = np.abs(np.arange(WINDOW) - SENSE_RADIUS)
    return np.maximum(r[:, None], r[None, :]) <= radius


def new_cell_counts(seen: np.ndarray, x: np.ndarray, y: np.ndarray, radius: int,
                    cell_offset: np.ndarray | None = None) -> np.ndarray:
    """(M, 8) int64: N_new of Eq. 2, the never-seen cells in the (2r+1)^2 window centred on each of the 8
    candidate cells around each drone.  Cells off the grid count as seen (nothing to discover there).
    ``seen`` may be a stack of grids (world.worlds), with each drone's ``cell_offset`` into it."""
    flat, valid = world_window_index(x, y, radius + 1, seen.shape[-1], cell_offset)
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
    return observe_worlds(Worlds.view(state), drones)


def observe_worlds(w: Worlds, drones: np.ndarray | None = None) -> Observations:
    """The observations of drones ``drones`` of a stack (indices into its (B * D) drones; default: all),
    world by world.  Worlds of one stack are observed at one tick; ``world`` tells each row's world
    (``w.ids``) when there are several."""
    ticks = w.ticks()
    if (ticks != ticks[0]).any():
        raise ValueError(f"the worlds of a stack are observed at one tick, not at ticks {sorted(set(ticks.tolist()))}")
    nd, n = w.n_drones, w.grid
    idx = np.arange(w.size * nd) if drones is None else np.asarray(drones)
    offset = w.cell_offset()
    offset = None if offset is None else offset[idx]
    x, y = w.x.reshape(-1)[idx], w.y.reshape(-1)[idx]
    windows = _windows(w, x, y, offset) if compiled_kernels() is None else _windows_compiled(w, x, y, offset)
    battery = w.battery.reshape(-1)[idx]
    return Observations(
        tick=int(ticks[0]), grid=n, drone_id=(idx % nd if w.size > 1 else idx).astype(np.int64) + 1, x=x, y=y,
        **windows,
        payload=w.payload.reshape(-1)[idx],
        energy=np.rint(np.minimum(np.maximum(battery, 0.0), 1.0) / ENERGY_QUANTUM).astype(np.int64),
        cooldown=w.cooldown.reshape(-1)[idx], mode=w.mode.reshape(-1)[idx],
        reward=w.reward.reshape(-1)[idx],
        world=None if w.size == 1 else w.ids[idx // nd])


def _windows(w: Worlds, x: np.ndarray, y: np.ndarray, offset: np.ndarray | None) -> dict[str, np.ndarray]:
    """The windows of an observation (the numpy reference of world.sensing_kernel.observe_windows)."""
    n, cfg = w.grid, w.cfg
    flat, valid = world_window_index(x, y, SENSE_RADIUS, n, offset)
    pflat, pvalid = inner(flat, PATCH_RADIUS), inner(valid, PATCH_RADIUS)
    return {
        "rho_fire": quantise_rho(gather(w.rho_fire, pflat, pvalid, 0.0)),
        "rho_cov": quantise_rho(gather(w.rho_cov, pflat, pvalid, 0.0)),
        "seen": gather(w.seen, flat, valid, True),
        "burning": (gather(w.cells, flat, valid, fire.EMPTY) == fire.BURNING) & detect_mask(cfg.drones.detect_radius),
        "drones": drones_in_windows(w, flat, valid),
        "n_new": new_cell_counts(w.seen, x, y, cfg.heuristic.count_radius, offset)}


def warm_sensing_kernels() -> None:
    """Load (or compile) the observation and sensing kernels now, as core.pheromone.warm_kernel does Eq. 4's."""
    if compiled_kernels() is not None:
        from . import sensing_kernel

        one, cells, grid = np.zeros(1, dtype=np.int64), np.zeros(1, np.uint8), np.zeros(1, bool)
        sensing_kernel.observe_windows(cells, grid, np.zeros(1, np.float32), np.zeros(1, np.float32), grid, one, one,
                                       one, 1, SENSE_RADIUS, PATCH_RADIUS, 1, 1, np.float32(RHO_QUANTUM),
                                       np.float32(1))
        sensing_kernel.sense_windows(grid.copy(), cells, grid, one, one, grid, one, 1, 1, SENSE_RADIUS, 1, 1, 1, 1, 1)


def _windows_compiled(w: Worlds, x: np.ndarray, y: np.ndarray, offset: np.ndarray | None) -> dict[str, np.ndarray]:
    """:func:`_windows` in one pass per drone (world.sensing_kernel), the same arrays."""
    from . import sensing_kernel

    cfg = w.cfg
    rows = np.zeros(x.size, dtype=np.int64) if offset is None else offset
    out = sensing_kernel.observe_windows(
        w.cells.reshape(-1), w.seen.reshape(-1), w.rho_fire.reshape(-1), w.rho_cov.reshape(-1), occupancy(w), x, y,
        rows, w.grid, SENSE_RADIUS, PATCH_RADIUS, cfg.drones.detect_radius, cfg.heuristic.count_radius,
        np.float32(RHO_QUANTUM), np.float32(np.iinfo(np.uint16).max))
    return dict(zip(("rho_fire", "rho_cov", "seen", "burning", "drones", "n_new"), out, strict=True))
