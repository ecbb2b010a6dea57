"""Drone bodies: moves under the global occupancy constraint, battery, return to base, refuelling."""

from __future__ import annotations

import numpy as np

from core.actions import MODE_RETURN, MODE_SEARCH, MOVE_DX, MOVE_DY, STAY
from core.config import Config

# Move index for each (sign dy, sign dx), row = dy + 1, col = dx + 1.
_TOWARD = np.full((3, 3), STAY, dtype=np.int64)
for _k in range(8):
    _TOWARD[MOVE_DY[_k] + 1, MOVE_DX[_k] + 1] = _k


def toward(x: np.ndarray, y: np.ndarray, tx: float, ty: float) -> np.ndarray:
    """The Moore move that brings each (x, y) one step closer to (tx, ty)."""
    return _TOWARD[np.sign(np.round(ty) - y).astype(np.int64) + 1, np.sign(np.round(tx) - x).astype(np.int64) + 1]


def resolve_moves(x: np.ndarray, y: np.ndarray, move: np.ndarray, alive: np.ndarray, n: int,
                  cell_offset: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Apply moves with the global occupancy constraint: never two live drones in one cell.

    A move off the grid is refused (the drone stays).  When several drones claim one cell, a drone
    already there (staying) keeps it; otherwise the lowest drone index wins; the others stay where
    they were, which may in turn block others, so claims are re-resolved until none conflict (at
    most D rounds: every round sends at least one drone back, and a sent-back drone never moves
    again).  Swaps are allowed.  Returns (new_x, new_y, off_grid, blocked) with boolean flags.
    ``cell_offset`` (drones of several worlds, world.worlds): each drone's world's first cell, so that
    drones of different worlds never claim one cell; each world's rounds are then those it has alone.
    """
    tx = x + MOVE_DX[move]
    ty = y + MOVE_DY[move]
    off_grid = (tx < 0) | (tx >= n) | (ty < 0) | (ty >= n)
    tx = np.where(off_grid | ~alive, x, tx)
    ty = np.where(off_grid | ~alive, y, ty)
    blocked = np.zeros(x.shape, dtype=bool)
    live = np.flatnonzero(alive)
    for _ in range(live.size + 1):
        key = ty[live] * n + tx[live]
        if cell_offset is not None:
            key += cell_offset[live]
        moving = (tx[live] != x[live]) | (ty[live] != y[live])
        # Sort claims by cell, then stayers first, then index: the first claim of each cell wins.
        order = np.lexsort((live, moving, key))
        k = key[order]
        losers = order[1:][k[1:] == k[:-1]]
        losers = losers[moving[losers]]
        if losers.size == 0:
            break
        idx = live[losers]
        tx[idx], ty[idx] = x[idx], y[idx]
        blocked[idx] = True
    return tx, ty, off_grid, blocked


def in_base(cfg: Config, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    d = cfg.drones
    return (x - d.base_x) ** 2 + (y - d.base_y) ** 2 <= d.base_radius**2


def update_modes(cfg: Config, x: np.ndarray, y: np.ndarray, payload: np.ndarray, battery: np.ndarray,
                 mode: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """Enter return-to-base on low battery (or an empty payload); refuel and reload inside the base.

    Mutates payload, battery and mode in place; returns a mask of the drones that were serviced.
    """
    d = cfg.drones
    low = battery < d.return_battery
    if d.return_when_empty:
        low |= payload <= 0
    mode[low & alive] = MODE_RETURN
    serviced = (mode == MODE_RETURN) & in_base(cfg, x, y) & alive
    battery[serviced] = 1.0
    payload[serviced] = d.payload
    mode[serviced] = MODE_SEARCH
    return serviced
