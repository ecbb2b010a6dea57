"""The compiled Eq. 4 of the drones' own maps (core.pheromone_kernel) gives the numpy reference's bits."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.factory import make_policy
from core import pheromone
from core.config import load, parse_link_spec
from world.engine import Engine

pytest.importorskip("numba")

TINY = float(np.finfo(np.float32).tiny)  # below it float32 values are subnormal: the kernel must keep them


def _tight_box(field: np.ndarray) -> tuple[int, int, int, int]:
    nz = np.argwhere(field)
    if nz.size == 0:
        return pheromone.EMPTY_BOX
    return int(nz[:, 0].min()), int(nz[:, 0].max()), int(nz[:, 1].min()), int(nz[:, 1].max())


@st.composite
def stacks(draw):
    """A stack of 1-3 small fields (values from subnormal to above the cap), their deposits, Eq. 4's knobs; up to
    40 columns, so that a row's non-zero ends are found across the kernel's blocks of 16 cells."""
    n, h, w = draw(st.integers(1, 3)), draw(st.integers(1, 9)), draw(st.integers(1, 40))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    scale = 10.0 ** draw(st.floats(-44, 1))
    fields = (rng.random((n, h, w)) * scale * (rng.random((n, h, w)) < draw(st.floats(0, 1)))).astype(np.float32)
    owners = rng.integers(0, n, size=draw(st.integers(0, 8)))
    cells = rng.integers(0, h * w, size=owners.size)  # repeats allowed: they add up in order
    order = np.argsort(owners, kind="stable")
    starts = np.searchsorted(owners[order], np.arange(n + 1))
    amounts = (rng.random(owners.size) * 3).astype(np.float32)
    knobs = dict(mu=draw(st.floats(0, 1)), evap=draw(st.floats(0.01, 0.999)),
                 cap=draw(st.one_of(st.none(), st.floats(0.05, 5))), reflect=draw(st.booleans()))
    return fields, cells[order], amounts, starts, knobs


@settings(deadline=None)  # the first example compiles the kernel (or loads it from numba's cache)
@given(stacks())
def test_the_kernel_gives_the_references_bits(case):
    fields, cells, amounts, starts, knobs = case
    boxes = np.array([_tight_box(f) for f in fields], dtype=np.int64)
    ref, ref_boxes = fields.copy(), boxes.copy()
    pheromone.diffuse_evaporate_stack(ref, ref_boxes, cells, amounts, starts, compiled=False, **knobs)
    out, out_boxes = fields.copy(), boxes.copy()
    pheromone.diffuse_evaporate_stack(out, out_boxes, cells, amounts, starts, compiled=True, **knobs)
    assert pheromone.compiled_kernels() is not None
    assert np.array_equal(ref.view(np.uint32), out.view(np.uint32))
    assert np.array_equal(ref_boxes, out_boxes)
    for field, box in zip(ref, ref_boxes, strict=True):  # the boxes stay tight where pheromone underflowed
        assert tuple(box) == _tight_box(field)


@pytest.mark.parametrize("col", [0, 1, 15, 16, 17, 31, 32, 47, 62, 63])
def test_a_rows_one_non_zero_cell_is_found_wherever_it_lies(col):
    """A wide, sparse field under a loose box (the whole grid, as a box may be): the tight box after the tick is
    the cell and its neighbours, found at every offset within the kernel's blocks of 16 cells."""
    field = np.zeros((1, 3, 64), dtype=np.float32)
    field[0, 1, col] = 1.0
    box = np.array([[0, 2, 0, 63]], dtype=np.int64)
    pheromone.diffuse_evaporate_stack(field, box, np.zeros(0, np.int64), np.zeros(0, np.float32),
                                      np.array([0, 0]), mu=0.5, evap=0.5, cap=5.0)
    assert tuple(box[0]) == _tight_box(field[0]) == (0, 2, max(col - 1, 0), min(col + 1, 63))


def test_subnormal_values_survive():
    field = np.zeros((1, 5, 5), dtype=np.float32)
    field[0, 2, 2] = np.float32(TINY / 64)
    box = np.array([_tight_box(field[0])], dtype=np.int64)
    pheromone.diffuse_evaporate_stack(field, box, np.zeros(0, np.int64), np.zeros(0, np.float32),
                                      np.array([0, 0]), mu=0.5, evap=0.99, cap=5.0)
    assert 0 < field[0, 2, 2] < TINY  # not flushed to zero


def _episode_digest(link: str, boundary: str) -> str:
    cfg = load(None, {"world": {"grid": 48, "ticks": 80, "ignitions": 3, "ignition_min_base_distance": 15},
                      "drones": {"count": 10}, "pheromone": {"boundary": boundary}, "link": parse_link_spec(link)})
    policy = make_policy("heuristic", cfg)
    policy.reset()
    engine = Engine(cfg, 5)
    h = hashlib.sha256()
    for _ in range(cfg.world.ticks):
        tick = engine.tick(lambda obs: policy.act(obs, 5))
        h.update(tick.obs.rho_fire.tobytes() + tick.obs.rho_cov.tobytes() + tick.actions.move.tobytes())
    h.update(engine.link.maps.fire.tobytes() + engine.link.maps.cov.tobytes() + engine.link.maps.box_cov.tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("link,boundary", [("loss=0.5", "absorbing"), ("loss=0.3,latency=4", "reflecting"),
                                           ("mode=gossip,loss=0.2", "absorbing"), ("mode=local", "reflecting")])
@pytest.mark.usefixtures("kernel_restored")
def test_an_episode_is_the_same_on_either_kernel(link, boundary):
    pheromone.use_kernel("numpy")
    reference = _episode_digest(link, boundary)
    pheromone.use_kernel("numba")
    assert pheromone.compiled_kernels() is not None
    assert _episode_digest(link, boundary) == reference


def test_an_unknown_kernel_is_named():
    with pytest.raises(ValueError, match="'fortran'"):
        pheromone.use_kernel("fortran")



@pytest.mark.usefixtures("kernel_restored")
def test_a_bad_kernel_in_the_environment_names_the_variable(monkeypatch):
    monkeypatch.setenv("EMBERSWARM_KERNEL", "fortran")
    pheromone._KERNELS.clear()
    with pytest.raises(ValueError, match="EMBERSWARM_KERNEL='fortran'"):
        pheromone.compiled_kernels()
