"""The drones' base on the grid: the cells of a disc around the base cell, clipped to the grid (pure numpy).

The world places, refuels and reloads drones on these cells (world.state.base_cells); the config widens an
unchosen radius until the disc holds the swarm (core.config.fit_base_radius).
"""

from __future__ import annotations

import math

import numpy as np

RADIUS_STEP = 0.01  # a widened radius is rounded up to this: its square then still holds its boundary cells


def disc_cells(cx: int, cy: int, radius: float, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """(xs, ys) of the cells within ``radius`` of (cx, cy) on a ``grid`` x ``grid`` map, nearest the centre
    first (ties by y, then x)."""
    r = int(np.ceil(radius))
    ys, xs = np.mgrid[cy - r:cy + r + 1, cx - r:cx + r + 1]
    dist2 = (xs - cx) ** 2 + (ys - cy) ** 2
    keep = (dist2 <= radius**2) & (xs >= 0) & (xs < grid) & (ys >= 0) & (ys < grid)
    xs, ys, dist2 = xs[keep], ys[keep], dist2[keep]
    order = np.lexsort((xs, ys, dist2))
    return xs[order].astype(np.int64), ys[order].astype(np.int64)


def smallest_radius(cx: int, cy: int, grid: int, count: int) -> float:
    """The smallest radius (rounded up to RADIUS_STEP) whose disc around (cx, cy) holds ``count`` cells of the
    grid; inf when the grid has fewer cells."""
    if count > grid * grid:
        return math.inf
    # every cell of the answer lies in this window: a quarter disc of side w already holds count cells
    w = math.isqrt(max(count, 1)) + 1
    r = int(math.ceil(w * math.sqrt(2))) + 1
    ys, xs = np.mgrid[max(cy - r, 0):min(cy + r + 1, grid), max(cx - r, 0):min(cx + r + 1, grid)]
    dist2 = np.sort(((xs - cx) ** 2 + (ys - cy) ** 2).ravel())
    return math.ceil(math.sqrt(float(dist2[count - 1])) / RADIUS_STEP) * RADIUS_STEP if count > 0 else 0.0
