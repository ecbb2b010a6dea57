"""The compiled observation windows (world.sensing_kernel) give the numpy reference's arrays, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import pheromone
from core.config import Config
from world import fire, sensing, step
from world.state import init_state
from world.worlds import Worlds

pytest.importorskip("numba")

TINY = float(np.finfo(np.float32).tiny)


@st.composite
def stacks(draw):
    """A stack of 1-3 worlds on a small grid with random cells, seen map and fields (zero, subnormal, on a
    quantum's half, past the wire's top), drones anywhere (edges and corners too, some lost), and a subset of
    them observed."""
    nb, n, nd = draw(st.integers(1, 3)), draw(st.integers(8, 14)), draw(st.integers(1, 6))
    cfg = Config().replace(world={"grid": n, "ignitions": 0},
                           drones={"count": nd, "base_x": 0, "base_y": 0, "base_radius": 3.0,
                                   "detect_radius": draw(st.integers(1, 3))},
                           heuristic={"count_radius": draw(st.integers(1, 3))},
                           reward={"window_radius": draw(st.integers(0, 7)),
                                   "collision_radius": draw(st.integers(0, 3))},
                           pheromone={"cov_deposit_radius": draw(st.integers(0, 3))})
    cfg = cfg.replace(drones={"seen_radius": draw(st.integers(0, 7))})
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    states = []
    for _ in range(nb):
        s = init_state(cfg, int(rng.integers(0, 1000)))
        s.cells[...] = rng.choice(np.array([fire.EMPTY, fire.VEGETATION, fire.BURNING, fire.BURNED], np.uint8),
                                  size=(n, n))
        s.seen[...] = rng.random((n, n)) < draw(st.floats(0, 1))
        for rho in (s.rho_fire, s.rho_cov):
            pick = rng.integers(0, 5, size=(n, n))
            values = np.array([0.0, TINY / 8, 0.0125, 0.0005, 70.0], dtype=np.float32)  # 0.0005: a half step
            rho[...] = values[pick] * (1 + rng.random((n, n)).astype(np.float32) * (pick == 2))
        cells = rng.choice(n * n, size=nd, replace=False)  # drones hold distinct cells
        s.x, s.y = (cells % n).astype(np.int64), (cells // n).astype(np.int64)
        s.alive = rng.random(nd) < 0.8
        states.append(s)
    w = Worlds.stack(states)
    drones = np.flatnonzero(rng.random(nb * nd) < 0.7)
    return w, drones


@settings(deadline=None)  # the first example compiles the kernel (or loads it from numba's cache)
@given(stacks())
@pytest.mark.usefixtures("kernel_restored")
def test_the_kernel_gives_the_references_observations(case):
    w, drones = case
    pheromone.use_kernel("numpy")
    reference = sensing.observe_worlds(w, drones)
    pheromone.use_kernel("numba")
    compiled = sensing.observe_worlds(w, drones)
    for name in ("rho_fire", "rho_cov", "seen", "burning", "drones", "n_new"):
        ref, out = getattr(reference, name), getattr(compiled, name)
        assert ref.dtype == out.dtype and ref.shape == out.shape and np.array_equal(ref, out), name


@settings(deadline=None)
@given(stacks())
@pytest.mark.usefixtures("kernel_restored")
def test_the_kernel_senses_what_the_reference_senses(case):
    """The step's stage 4 (world.step._sense_reference against _sense_compiled): the counts, the seen map it
    marks, the burning windows, the near-drone flags and each world's deposits in their order."""
    w, _ = case
    other = Worlds.stack([s.copy() for s in w.states])
    pheromone.use_kernel("numba")
    args = (w.x.reshape(-1), w.y.reshape(-1), w.alive.reshape(-1), w.cell_offset())
    reference = step._sense_reference(w, *args)
    compiled = step._sense_compiled(other, *args)
    for name, ref, out in zip(("newly", "already", "first_seen", "burning", "detected", "near"), reference[:6],
                              compiled[:6], strict=True):
        assert ref.dtype == out.dtype and ref.shape == out.shape and np.array_equal(ref, out), name
    for ref_cells, out_cells in zip(reference[6:], compiled[6:], strict=True):  # fire, then coverage deposits
        assert len(ref_cells) == len(out_cells) == w.size
        for a, b in zip(ref_cells, out_cells, strict=True):
            assert a.dtype == b.dtype and np.array_equal(a, b)
    assert np.array_equal(w.seen, other.seen)
