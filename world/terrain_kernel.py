"""The vegetation noise's smoothing, compiled (numba): scipy.ndimage.gaussian_filter(a, sigma, mode="wrap") of a
float64 grid with the same bits, each output the same sum in the same order.

Why it earns its place: every episode seed draws its vegetation from two smoothed noise fields (world.terrain),
and training gives every episode a seed of its own; scipy's line-by-line filter took 2.7 ms a field here (6 ms
with cold caches inside a collection), two fields a world, about a third of its set-up (1.2 ms a field here).
The loops below run over whole rows, which the compiler vectorises.

scipy (NI_Correlate1D, symmetric kernel) filters axis 0, then axis 1, each output as
``o = x[i] * w[r]`` then ``o += (x[i - j] + x[i + j]) * w[r - j]`` for j = r, r - 1, ..., 1, with the line
extended periodically ("wrap") however long the kernel is; float64 throughout, no fused multiply-add (none is
allowed here either: numba's fastmath is off).  ``tests/world/test_terrain_kernel.py`` compares the two bit for
bit, and ``EMBERSWARM_KERNEL=numpy`` runs scipy instead.
"""

from __future__ import annotations

import numba
import numpy as np

_U = numba.uint64  # unsigned loop indices: no wraparound check per access (core.pheromone_kernel)


def gaussian_weights(sigma: float, truncate: float = 4.0) -> np.ndarray:
    """scipy.ndimage.gaussian_filter1d's weights for order 0: radius int(truncate * sigma + 0.5), normalised,
    reversed for correlation (symmetric, so the same)."""
    radius = int(truncate * float(sigma) + 0.5)
    x = np.arange(-radius, radius + 1)
    phi = np.exp(-0.5 / (sigma * sigma) * x**2)
    return (phi / phi.sum())[::-1].copy()


@numba.njit(cache=True, nogil=True)
def smooth_wrap(a: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The separable correlation of the (H, W) float64 ``a`` with the odd, symmetric ``weights`` along axis 0
    and then axis 1, periodic at the edges (the module's docstring)."""
    h, w = a.shape
    r = weights.size // 2
    mid = np.empty_like(a)
    for i in range(h):
        row, centre = mid[i], weights[r]
        src = a[i]
        for c in range(_U(0), _U(w)):
            row[c] = src[c] * centre
        for j in range(r, 0, -1):
            above, below, wj = a[(i - j) % h], a[(i + j) % h], weights[r - j]
            for c in range(_U(0), _U(w)):
                row[c] += (above[c] + below[c]) * wj
    out = np.empty_like(a)
    line = np.empty(w + 2 * r)  # a row of mid, extended periodically on both sides
    for i in range(h):
        for k in range(w + 2 * r):
            line[k] = mid[i, (k - r) % w]
        row, centre = out[i], weights[r]
        for c in range(_U(0), _U(w)):
            row[c] = line[c + _U(r)] * centre
        for j in range(r, 0, -1):
            left, right, wj = line[r - j:r - j + w], line[r + j:r + j + w], weights[r - j]
            for c in range(_U(0), _U(w)):
                row[c] += (left[c] + right[c]) * wj
    return out
