"""Static maps of a scenario: terrain elevation and vegetation (type per cell, -1 = non-burnable)."""

from __future__ import annotations

import numpy as np

from core.config import VEGETATION_TYPES, Config
from core.pheromone import compiled_kernels

NO_VEGETATION = -1


def elevation(cfg: Config, rng: np.random.Generator) -> np.ndarray:
    """Elevation in metres, float32 [y, x]."""
    t, n = cfg.terrain, cfg.world.grid
    if t.kind == "flat":
        return np.zeros((n, n), dtype=np.float32)
    y, x = np.mgrid[0:n, 0:n].astype(np.float64)
    if t.kind == "incline":
        # A plane rising toward compass bearing uphill_toward_deg (0 = north = +y, 90 = east = +x).
        b = np.deg2rad(t.uphill_toward_deg)
        along = (x * np.sin(b) + y * np.cos(b)) * t.cell_size_m
        z = along * np.tan(np.deg2rad(t.slope_deg))
        z -= z.min()
    else:
        z = np.zeros((n, n))
        for _ in range(t.hills):
            cx, cy = rng.uniform(0, n, size=2)
            r = t.hill_radius_cells * rng.uniform(0.6, 1.4)
            z += t.hill_height_m * rng.uniform(0.5, 1.0) * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * r * r))
    return z.astype(np.float32)


def _stable_argsort(values: np.ndarray) -> np.ndarray:
    """``np.argsort(values, kind="stable")``, by the vectorised quicksort (5x faster on a 300x300 field here) when
    the values are all distinct: then the sorted order is unique and both sorts give it."""
    order = np.argsort(values)
    ordered = values[order]
    if np.any(ordered[1:] == ordered[:-1]):  # ties: only the stable sort orders them by index
        return np.argsort(values, kind="stable")
    return order


def smooth(noise: np.ndarray, sigma: float) -> np.ndarray:
    """scipy.ndimage.gaussian_filter(noise, sigma, mode="wrap") of a float64 grid: on the compiled kernel
    (world.terrain_kernel, the same bits) unless core.pheromone.compiled_kernels chose the reference."""
    if compiled_kernels() is not None:
        from .terrain_kernel import gaussian_weights, smooth_wrap

        return smooth_wrap(noise, gaussian_weights(sigma))
    # imported here: scipy.ndimage takes about 0.5 s to load, which a drone process (it imports world's
    # state through the maps but never draws a terrain) need not pay
    from scipy.ndimage import gaussian_filter

    return gaussian_filter(noise, sigma, mode="wrap")


def vegetation(cfg: Config, rng: np.random.Generator) -> np.ndarray:
    """Vegetation type index per cell (into VEGETATION_TYPES), NO_VEGETATION where nothing burns.

    Cells are drawn in spatially correlated patches (smoothed noise, correlation length
    vegetation.patch_cells) so that bare ground forms firebreak-like clearings, not salt-and-pepper.
    """
    v, n = cfg.vegetation, cfg.world.grid

    def field() -> np.ndarray:
        noise = rng.standard_normal((n, n))
        if v.patch_cells > 0:
            noise = smooth(noise, v.patch_cells / 2)
        # Rank-transform to exact uniform quantiles so `density` is the burnable share exactly.
        ranks = np.empty(n * n)
        ranks[_stable_argsort(noise.reshape(-1))] = np.arange(n * n)
        return ((ranks + 0.5) / (n * n)).reshape(n, n)

    veg = np.full((n, n), NO_VEGETATION, dtype=np.int8)
    burnable = field() < v.density
    if v.kind == "mixed":
        w = np.array([v.mixed_weights[k] for k in VEGETATION_TYPES], dtype=np.float64)
        edges = np.cumsum(w / w.sum())
        kind = np.searchsorted(edges, field(), side="right").clip(0, len(VEGETATION_TYPES) - 1)
        veg[burnable] = kind[burnable]
    else:
        veg[burnable] = VEGETATION_TYPES.index(v.kind)
    return veg
