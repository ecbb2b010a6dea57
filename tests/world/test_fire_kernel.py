"""The compiled spread draws (world.fire_kernel) give the numpy reference's fire, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import pheromone
from world import fire

pytest.importorskip("numba")


@st.composite
def fires(draw):
    """A stack of 1-3 small worlds: cells of every state, spread tables with zeros (as at the edges and on bare
    ground) and probabilities up to 1, fuel of 1-3 ticks, keys of either sign, ticks up to 10^6."""
    nb, n = draw(st.integers(1, 3)), draw(st.integers(1, 12))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    cells = rng.choice(np.array([fire.EMPTY, fire.VEGETATION, fire.BURNING, fire.BURNED], dtype=np.uint8),
                       size=(nb, n, n), p=rng.dirichlet(np.ones(4)))
    fuel = np.where(cells == fire.BURNING, rng.integers(1, 4, size=cells.shape), 0).astype(np.int16)
    prob = (rng.random((nb, fire.DIRS, n, n)) * (rng.random((nb, fire.DIRS, n, n)) < draw(st.floats(0, 1))))
    prob = prob.astype(np.float32)
    for d in range(fire.DIRS):  # the tables' invariant: no source beyond the grid's edge
        fire.zero_sourceless_edges(prob[:, d], int(fire.MOVE_DX[d]), int(fire.MOVE_DY[d]))
    burn = rng.integers(1, 9, size=(nb, n * n)).astype(np.int16)
    keys = rng.integers(-2**63, 2**63 - 1, size=nb, dtype=np.int64)
    ticks = rng.integers(0, 10**6, size=nb).astype(np.int64)
    return cells, fuel, prob.reshape(nb, -1), burn, keys, ticks


def _run(kernel: str, case: tuple) -> tuple[np.ndarray, ...]:
    cells, fuel, prob, burn, keys, ticks = case
    cells, fuel = cells.copy(), fuel.copy()
    pheromone.use_kernel(kernel)
    ignited, burning = fire.fire_steps(cells, fuel, prob, burn, keys, ticks)
    return cells, fuel, ignited, burning


@settings(deadline=None)  # the first example compiles the kernel (or loads it from numba's cache)
@given(fires())
@pytest.mark.usefixtures("kernel_restored")
def test_the_kernel_gives_the_references_fire(case):
    reference = _run("numpy", case)
    compiled = _run("numba", case)
    assert fire._spread_kernel() is not None
    for ref, out in zip(reference, compiled, strict=True):
        assert ref.dtype == out.dtype and np.array_equal(ref, out)


@pytest.mark.usefixtures("kernel_restored")
def test_the_kernel_ignites_what_the_draws_say():
    """A burning cell amid vegetation on a 3 x 3 grid: each neighbour is reached exactly when its draw
    core.counter_rng.uniform(key, STREAM_FIRE, tick, source, direction) is below its probability."""
    from core.counter_rng import STREAM_FIRE, uniform

    cells = np.full((1, 3, 3), fire.VEGETATION, dtype=np.uint8)
    cells[0, 1, 1] = fire.BURNING
    fuel = np.zeros((1, 3, 3), dtype=np.int16)
    fuel[0, 1, 1] = 2
    prob = np.full((1, fire.DIRS, 3, 3), 0.5, dtype=np.float32)
    key, tick = -12345, 77
    u = uniform(key, STREAM_FIRE, tick, 4, np.arange(fire.DIRS))
    expected = np.sort(4 + fire._offsets(3)[u < 0.5])
    assert 0 < expected.size < fire.DIRS  # this key and tick reach some neighbours, not all
    _, _, ignited, burning = _run("numba", (cells, fuel, prob.reshape(1, -1), np.full((1, 9), 3, np.int16),
                                            np.array([key]), np.array([tick])))
    assert np.array_equal(ignited, expected)
    assert burning.tolist() == [1 + expected.size]
