"""The fire's spread draws, compiled (numba): the same candidates, the same counter-based draws and the same
comparisons as the numpy reference in ``world.fire.fire_steps``, in one pass over the burning cells, and those
cells found eight at a time.

Why it earns its place: the reference builds about twenty arrays of 8 x (burning cells) a tick (targets, masks,
gathers, the hash's passes), 36 ns a target; a batch of 16 training worlds burns about 4,000 cells a tick, so
the fire took 1.2 ms of each tick.  ``emberswarm bench world --batch`` and ``bench collect`` time it within the
step.  The numpy path stays the reference: ``tests/world/test_fire_kernel.py`` compares the two bit for bit,
and ``EMBERSWARM_KERNEL=numpy`` runs it instead.

The draw of a (source cell, direction) is core.counter_rng.uniform(key, STREAM_FIRE, tick, source, direction):
splitmix64's finaliser folded over the parts; the caller folds the scalar prefix (key, stream, tick) of each
world, this folds the cell and the direction, all in wrapping uint64 arithmetic, and compares the float64
uniform with the float32 probability widened to float64, as numpy's mixed comparison does.
"""

from __future__ import annotations

import numba
import numpy as np

from core.cells import BURNING, VEGETATION
from core.counter_rng_kernel import mix, unit

_VEGETATION = np.uint8(VEGETATION)


@numba.njit(cache=True, nogil=True)
def spread_hits(cells: np.ndarray, prob: np.ndarray, burning: np.ndarray, prefix: np.ndarray, offsets: np.ndarray,
                nn: int) -> np.ndarray:
    """The targets the fire reaches this tick (flat cells of the stack, repeats possible, in no particular
    order): for every burning cell ``burning[i]`` (flat in the stack of worlds of ``nn`` cells each) and each
    direction d, the target at ``offsets[d]`` from it inside its world, when its spread probability
    ``prob[world, d, target]`` > 0 and the target is vegetation, is reached when its draw < that probability.
    ``prefix[world]``: the hash of (key, STREAM_FIRE, tick) of each world."""
    hits = np.empty(burning.size * offsets.size, dtype=np.int64)
    m = 0
    dirs = offsets.size
    for i in range(burning.size):
        world = burning[i] // nn
        start = world * nn
        source = burning[i] - start
        h = prefix[world]
        for d in range(dirs):
            target = source + offsets[d]
            if target < 0 or target >= nn:
                continue
            if cells[start + target] != _VEGETATION:  # first: most targets burn or have burned, and the cells
                continue  # are a fifth of the spread table's bytes (fewer cache misses)
            p = prob[(world * dirs + d) * nn + target]
            if not p > 0:
                continue
            if unit(mix(mix(h ^ np.uint64(source)) ^ np.uint64(d))) < np.float64(p):
                hits[m] = start + target
                m += 1
    return hits[:m]


_TWOS, _ONES, _HIGHS = np.uint64(0x0202020202020202), np.uint64(0x0101010101010101), np.uint64(0x8080808080808080)
_BURNING, _BURNING_WORD = np.uint8(BURNING), np.uint64(BURNING)


@numba.njit(cache=True, nogil=True)
def burning_cells(words: np.ndarray, tail: np.ndarray) -> np.ndarray:
    """``np.flatnonzero(cells == BURNING)`` of a flat uint8 grid given as its whole 8-byte ``words`` and the
    ``tail`` bytes after them: ascending flat indices.  A word holds a burning cell exactly when some byte of
    word ^ 0x0202... is zero, which (x - 0x0101...) & ~x & 0x8080... tells without a false positive; only such
    words are read byte by byte (a fire is a small part of its grid)."""
    hits = np.empty(words.size, dtype=np.bool_)
    total = 0
    for i in range(words.size):
        v = words[i] ^ _TWOS
        hits[i] = ((v - _ONES) & ~v & _HIGHS) != np.uint64(0)
        total += hits[i]
    out = np.empty(8 * total + tail.size, dtype=np.int64)
    m = 0
    for i in range(words.size):
        if hits[i]:
            for b in range(8):  # little-endian: byte b of the word is cell 8 i + b
                if (words[i] >> np.uint64(8 * b)) & np.uint64(0xFF) == _BURNING_WORD:
                    out[m] = 8 * i + b
                    m += 1
    start = 8 * words.size
    for j in range(tail.size):
        if tail[j] == _BURNING:
            out[m] = start + j
            m += 1
    return out[:m]
