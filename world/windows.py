"""Square windows around drones, gathered from [y, x] grids (cells off the grid are flagged)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=16)
def offsets(radius: int) -> tuple[np.ndarray, np.ndarray]:
    """(dy, dx) of a (2r+1, 2r+1) window; row index = dy + r (dy grows north), col = dx + r."""
    r = np.arange(-radius, radius + 1)
    dy, dx = np.meshgrid(r, r, indexing="ij")
    return dy, dx


@lru_cache(maxsize=16)
def _span(radius: int) -> np.ndarray:
    return np.arange(-radius, radius + 1)


def window_index(x: np.ndarray, y: np.ndarray, radius: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat grid indices (M, k, k) of the windows (clipped into the grid) and their in-grid mask."""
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
