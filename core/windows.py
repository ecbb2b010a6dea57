"""Square windows around drones, gathered from [y, x] grids (cells off the grid are flagged)."""

from __future__ import annotations

import threading
from functools import lru_cache

import numpy as np


@lru_cache(maxsize=16)
def _span(radius: int) -> np.ndarray:
    return np.arange(-radius, radius + 1)


_RECENT = threading.local()  # per thread: {positions: {radius: (flat, valid)}}, the last few computed
_RECENT_KEPT = 8


def window_index(x: np.ndarray, y: np.ndarray, radius: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat grid indices (M, k, k) of the windows (clipped into the grid) and their in-grid mask.

    Read-only arrays.  One tick asks for windows at the same positions several times (the step's
    sensing, the observation, the heuristic's counts, the link's patches), at radii 2 to 4: the
    windows of the last few position sets are kept at the widest radius asked so far, and narrower
    ones are their centred parts (equal values: a window's cells do not depend on its radius)."""
    recent = getattr(_RECENT, "windows", None)
    if recent is None:
        recent = _RECENT.windows = {}
        _RECENT.widest = 0
    key = (n, x.shape, x.dtype.str, y.dtype.str, x.tobytes(), y.tobytes())
    entry = recent.get(key)
    if entry is None or max(entry) < radius:
        if len(recent) >= _RECENT_KEPT:
            recent.clear()
        _RECENT.widest = wide = max(radius, _RECENT.widest)
        entry = recent[key] = {wide: _readonly(*_window_index(x, y, wide, n))}
    if radius not in entry:
        flat, valid = entry[max(entry)]
        # contiguous copies: numpy gathers through a strided index array 2-3 times slower
        entry[radius] = _readonly(np.ascontiguousarray(inner(flat, radius)),
                                  np.ascontiguousarray(inner(valid, radius)))
    return entry[radius]


def world_window_index(x: np.ndarray, y: np.ndarray, radius: int, n: int,
                       cell_offset: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`window_index` of drones of several stacked n x n grids: ``cell_offset`` (M,) is where each
    drone's grid starts in the flattened stack (None: one grid)."""
    flat, valid = window_index(x, y, radius, n)
    return (flat, valid) if cell_offset is None else (flat + cell_offset[:, None, None], valid)


def _readonly(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    for a in arrays:
        a.flags.writeable = False
    return arrays


def _window_index(x: np.ndarray, y: np.ndarray, radius: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    r = _span(radius)
    wy = y[:, None] + r  # rows and columns separately: the window is their outer product
    wx = x[:, None] + r
    cy = np.minimum(np.maximum(wy, 0), n - 1)
    cx = np.minimum(np.maximum(wx, 0), n - 1)
    valid = (cy == wy)[:, :, None] & (cx == wx)[:, None, :]
    flat = (cy * n)[:, :, None] + cx[:, None, :]
    return flat, valid


def gather(grid: np.ndarray, flat: np.ndarray, valid: np.ndarray, outside) -> np.ndarray:
    """Window values of ``grid``; ``outside`` where the window leaves the grid."""
    vals = grid.reshape(-1)[flat]
    vals[~valid] = outside
    return vals


def inner(window: np.ndarray, radius: int) -> np.ndarray:
    """The centred (2r+1)-window of a larger centred window (last two axes)."""
    c = window.shape[-1] // 2
    return window[..., c - radius:c + radius + 1, c - radius:c + radius + 1]
