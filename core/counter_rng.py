"""Counter-based random numbers: a pure function of (key, counters), vectorised over numpy arrays.

Every random decision in EmberSwarm is a hash of who decides, when, and about what: a drone's
draws are keyed by (episode seed, drone id, tick, slot) and the fire's by (episode seed, tick,
cell, direction).  So a drone process that only knows its own id reproduces exactly the numbers
the in-process simulator gave that drone, and two algorithms on the same seed see the same
weather of chance for the fire (common random numbers), whatever the other cells did.
"""

from __future__ import annotations

import numpy as np

# splitmix64's finaliser (Steele et al. 2014): z += GOLDEN; z = (z ^ z>>30)*M1; z = (z ^ z>>27)*M2; z ^ z>>31,
# wrapping uint64 arithmetic.  As Python ints for the scalar parts of a key, as numpy for the arrays.
_GOLDEN_INT, _M1_INT, _M2_INT = 0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB
_GOLDEN, _M1, _M2 = np.uint64(_GOLDEN_INT), np.uint64(_M1_INT), np.uint64(_M2_INT)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
_MASK = (1 << 64) - 1
_TO_UNIT = 2.0**-53

# Stream tags keep independent uses of one key apart.
STREAM_DRONE = 1
STREAM_FIRE = 2
STREAM_WORLD_INIT = 3
STREAM_TRAINER = 4
STREAM_TRAIN_EVAL = 5
# The link model's draws share tag 5 with the evaluation seeds (the value is kept: every link result was
# drawn with it).  They never meet: the evaluation seeds hash the 2-word key (0, 5), the link draws
# 8-word keys (seed, 5, direction, tick, sender, receiver, serial, draw).
STREAM_LINK = 5


def _mix_int(z: int) -> int:
    """The finaliser on a Python int: the same uint64 arithmetic, without numpy's per-call cost."""
    z = (z + _GOLDEN_INT) & _MASK
    z = ((z ^ (z >> 30)) * _M1_INT) & _MASK
    z = ((z ^ (z >> 27)) * _M2_INT) & _MASK
    return z ^ (z >> 31)


def _mix_inplace(z: np.ndarray) -> None:
    """The finaliser writing into ``z`` (a uint64 array)."""
    z += _GOLDEN
    z ^= z >> _S30
    z *= _M1
    z ^= z >> _S27
    z *= _M2
    z ^= z >> _S31


def hash64(*parts: int | np.ndarray) -> np.ndarray:
    """Hash any number of integer scalars/arrays (broadcast together) into uint64: the parts folded in
    order, h <- finaliser(h ^ part), from h = 0."""
    # The leading scalar parts (seed, stream, tick, ...) are folded in Python ints: most calls hash
    # a few scalars before one or two arrays, and numpy's 0-d arithmetic costs ~1 us an operation.
    h, i = 0, 0
    while i < len(parts) and isinstance(parts[i], (int, np.integer)):
        h = _mix_int(h ^ (int(parts[i]) & _MASK))
        i += 1
    if i == len(parts):
        return np.uint64(h)
    z = np.asarray(np.asarray(parts[i]).astype(np.uint64) ^ np.uint64(h))  # an array even when 0-d
    _mix_inplace(z)
    for p in parts[i + 1:]:
        z = np.asarray(z ^ np.asarray(p).astype(np.uint64))  # not in place: a later part may broadcast z wider
        _mix_inplace(z)
    return z


def uniform(*parts: int | np.ndarray) -> np.ndarray:
    """Uniform float64 in [0, 1), one per broadcast element of ``parts``."""
    return (hash64(*parts) >> np.uint64(11)).astype(np.float64) * _TO_UNIT


def episode_seed(base_seed: int, episode: int) -> int:
    """Seed of episode k of a run started with ``--seed base_seed``: depends on (base_seed, k) only."""
    return int(hash64(base_seed, episode) >> np.uint64(1))


def drone_uniforms(seed: int | np.ndarray, drone_ids: np.ndarray, tick: int, n: int, stream: int = 0) -> np.ndarray:
    """(M, n) uniforms for drones ``drone_ids`` at ``tick``; slot ``stream`` separates users.  ``seed`` may
    be one per drone (M,) (drones of several episodes at once): the same numbers as each episode's alone."""
    kernel = _kernel()
    if kernel is not None:
        ids = np.asarray(drone_ids, dtype=np.int64)
        seeds = np.ascontiguousarray(np.broadcast_to(np.asarray(seed, dtype=np.int64), ids.shape))
        return kernel.drone_uniforms(seeds, STREAM_DRONE, int(stream), int(tick), ids, int(n))
    ids = np.asarray(drone_ids, dtype=np.int64)[:, None]
    slots = np.arange(n, dtype=np.int64)[None, :]
    if np.ndim(seed):
        seed = np.asarray(seed, dtype=np.int64)[:, None]
    return uniform(seed, STREAM_DRONE, stream, tick, ids, slots)


_WARMED: list = []  # [core.counter_rng_kernel] once warm_uniforms loaded it in this process


def warm_uniforms() -> None:
    """Load the compiled uniforms (core.counter_rng_kernel) where the compiled kernels are in use in this process
    (world.engine.warm_kernels calls it when a Sim is made).  Until then drone_uniforms runs numpy's: a drone
    process, which loads no kernel, neither imports numba for its draws nor compiles inside a tick."""
    from .pheromone import kernels_loaded

    if kernels_loaded() and not _WARMED:
        from . import counter_rng_kernel

        counter_rng_kernel.drone_uniforms(np.zeros(1, dtype=np.int64), 0, 0, 0, np.zeros(1, dtype=np.int64), 1)
        _WARMED.append(counter_rng_kernel)


def _kernel():
    """The compiled uniforms once warmed, while the kernel switch (core.pheromone.use_kernel,
    ``EMBERSWARM_KERNEL``) chooses numba; None: numpy's."""
    if not _WARMED:
        return None
    from .pheromone import kernels_loaded

    return _WARMED[0] if kernels_loaded() else None


def generator(seed: int, stream: int) -> np.random.Generator:
    """A classic numpy Generator for one-off draws (terrain, ignition placement)."""
    return np.random.default_rng(np.random.SeedSequence([seed, stream]))
