"""The compiled drone uniforms (core.counter_rng_kernel) give numpy's numbers, and only where they were warmed."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import counter_rng, pheromone

pytest.importorskip("numba")

INT64 = st.integers(-2**63, 2**63 - 1)


@settings(deadline=None)  # the first example compiles the kernel (or loads it from numba's cache)
@given(st.integers(0, 40), st.integers(1, 12), st.integers(0, 10**9), st.integers(0, 9), st.booleans(), INT64,
       st.integers(0, 2**32 - 1))
@pytest.mark.usefixtures("kernel_restored")
def test_the_kernel_gives_numpys_uniforms(m, n, tick, stream, per_row, seed, draw):
    """One seed for every row or one per row (drones of several episodes), seeds of either sign."""
    rng = np.random.default_rng(draw)
    ids = rng.integers(1, 10**6, size=m)
    seeds = rng.integers(-2**63, 2**63 - 1, size=m, dtype=np.int64) if per_row else seed
    pheromone.use_kernel("numpy")
    expected = counter_rng.drone_uniforms(seeds, ids, tick, n, stream)
    pheromone.use_kernel("numba")
    counter_rng.warm_uniforms()
    assert counter_rng._kernel() is not None
    got = counter_rng.drone_uniforms(seeds, ids, tick, n, stream)
    assert got.shape == expected.shape == (m, n) and np.array_equal(got.view(np.uint64), expected.view(np.uint64))


def test_a_process_that_loads_no_kernel_draws_without_numba():
    """A drone process (no world, no own maps) draws its uniforms in numpy: numba is never imported for them."""
    code = ("import sys, numpy as np; from core.counter_rng import drone_uniforms; "
            "drone_uniforms(7, np.arange(1, 4), 5, 3); print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "False"
