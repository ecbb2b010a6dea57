"""The drones' counter-based uniforms, compiled (numba): core.counter_rng.drone_uniforms with the same bits.

Why it earns its place: every policy draws them for every drone each tick (the fusion's 3, the heuristic's 8
tie-breaks, the Levy flight's); numpy's version is about twenty calls on small arrays, 32 us a call for one
world's 50 drones, 7 % of a one-episode training collection (`emberswarm bench collect`).  Integer arithmetic
only, so the same numbers by construction; ``tests/agent/test_counter_rng_kernel.py`` compares the two, and
``EMBERSWARM_KERNEL=numpy`` (or no numba: a drone process's image) runs numpy's.
"""

from __future__ import annotations

import numba
import numpy as np

_GOLDEN, _M1, _M2 = np.uint64(0x9E3779B97F4A7C15), np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TO_UNIT = 2.0**-53


@numba.njit(cache=True, nogil=True)
def mix(z: np.uint64) -> np.uint64:
    """splitmix64's finaliser (core.counter_rng._mix_int), every constant a uint64 (numba widens a uint64 mixed
    with an int to float); world.fire_kernel folds the fire's draws with it too."""
    z = z + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@numba.njit(cache=True, nogil=True)
def unit(z: np.uint64) -> np.float64:
    """core.counter_rng.uniform's float64 in [0, 1) of a hash: its top 53 bits."""
    return np.float64(z >> _S11) * _TO_UNIT


@numba.njit(cache=True, nogil=True)
def drone_uniforms(seeds: np.ndarray, stream_tag: int, stream: int, tick: int, ids: np.ndarray,
                   n: int) -> np.ndarray:
    """(M, n) uniforms: row i, slot k is uniform(seeds[i], stream_tag, stream, tick, ids[i], k), the parts folded
    in order as core.counter_rng.hash64 folds them, h <- finaliser(h ^ part) from h = 0."""
    out = np.empty((ids.size, n), dtype=np.float64)
    for i in range(ids.size):
        h = mix(mix(mix(mix(np.uint64(seeds[i])) ^ np.uint64(stream_tag)) ^ np.uint64(stream)) ^ np.uint64(tick))
        h = mix(h ^ np.uint64(ids[i]))
        for k in range(n):
            out[i, k] = unit(mix(h ^ np.uint64(k)))
    return out
