"""The drones' base on the grid: the cells of a disc around the base cell, clipped to the grid.

The world places, refuels and reloads drones on these cells (world.state.base_cells); the config widens an
unchosen radius until the disc holds the swarm (core.config.fit_base_radius).  One pure-Python rule (_disc)
serves both, so core.config stays numpy-free (the agent command pins BLAS threads before numpy loads); only the
world's arrays of the cells are numpy's.
"""

from __future__ import annotations

import math

RADIUS_STEP = 0.01  # a widened radius is rounded up to this: its square then still holds its boundary cells


def _window(cx: int, cy: int, r: int, grid: int) -> list[tuple[int, int, int]]:
    """(dx^2 + dy^2, y, x) of every grid cell within the square window of half-side ``r`` around (cx, cy)."""
    xs = range(max(cx - r, 0), min(cx + r + 1, grid))
    return [((x - cx) ** 2 + (y - cy) ** 2, y, x) for y in range(max(cy - r, 0), min(cy + r + 1, grid)) for x in xs]


def _disc(cx: int, cy: int, radius: float, grid: int) -> list[tuple[int, int, int]]:
    """The cells within ``radius`` of (cx, cy), as _window gives them: the one rule of what the base holds."""
    limit = radius**2
    return [cell for cell in _window(cx, cy, math.ceil(radius), grid) if cell[0] <= limit]


def disc_count(cx: int, cy: int, radius: float, grid: int) -> int:
    """How many cells of a ``grid`` x ``grid`` map lie within ``radius`` of (cx, cy)."""
    return len(_disc(cx, cy, radius, grid))


def disc_cells(cx: int, cy: int, radius: float, grid: int):
    """(xs, ys) of the cells within ``radius`` of (cx, cy) on a ``grid`` x ``grid`` map, as int64 arrays,
    nearest the centre first (ties by y, then x)."""
    import numpy as np

    cells = sorted(_disc(cx, cy, radius, grid))
    return (np.array([c[2] for c in cells], dtype=np.int64).reshape(-1),
            np.array([c[1] for c in cells], dtype=np.int64).reshape(-1))


def smallest_radius(cx: int, cy: int, grid: int, count: int) -> float:
    """The smallest radius (rounded up to RADIUS_STEP) whose disc around (cx, cy) holds ``count`` cells of the
    grid; inf when the grid has fewer cells."""
    if count > grid * grid:
        return math.inf
    if count <= 1:
        return 0.0
    # every cell of the answer lies in this window: a quarter disc of side w already holds count cells
    w = math.isqrt(count) + 1
    d2 = sorted(_window(cx, cy, math.ceil(w * math.sqrt(2)) + 1, grid))[count - 1][0]
    return math.ceil(math.sqrt(d2) / RADIUS_STEP) * RADIUS_STEP
