"""Eq. 4 (core/pheromone.py) against a hand-written per-cell loop, and the mass behaviour of diffusion."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from core.pheromone import diffuse_evaporate, neighbour_sum


def reference_eq4(rho: np.ndarray, deposit: np.ndarray, mu: float, evap: float, cap: float | None) -> np.ndarray:
    """rho'(x,y) = evap * [(1 - mu) rho(x,y) + dep(x,y) + mu/8 * sum of the in-grid Moore neighbours], capped."""
    h, w = rho.shape
    out = np.zeros((h, w), dtype=np.float64)
    for y in range(h):
        for x in range(w):
            nsum = 0.0
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    if (dy or dx) and 0 <= y + dy < h and 0 <= x + dx < w:
                        nsum += float(rho[y + dy, x + dx])
            v = evap * ((1.0 - mu) * float(rho[y, x]) + float(deposit[y, x]) + mu / 8.0 * nsum)
            out[y, x] = v if cap is None else min(v, cap)
    return out


def _random_case(seed: int, shape=(9, 13)):
    rng = np.random.default_rng(seed)
    rho = (rng.random(shape) * 3.0).astype(np.float32)
    rho[rng.random(shape) < 0.4] = 0.0
    rho[0, :] = rng.random(shape[1]) * 2.0  # mass on the borders too
    rho[:, -1] = rng.random(shape[0]) * 2.0
    cells = rng.integers(0, rho.size, size=25)
    cells = np.concatenate([cells, [0, rho.size - 1, shape[1] - 1, cells[0], cells[0]]])  # corners + repeats
    mu, evap = float(rng.uniform(0.05, 0.9)), float(rng.uniform(0.5, 0.99))
    return rho, cells, mu, evap


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("cap", [None, 1.5])
def test_eq4_sparse_deposit_matches_loop(seed, cap):
    rho, cells, mu, evap = _random_case(seed)
    amount = 0.7
    dense = np.zeros(rho.shape)
    np.add.at(dense.reshape(-1), cells, amount)  # repeated indices add up
    got = diffuse_evaporate(rho, (cells, amount), mu, evap, cap)
    assert got.dtype == np.float32 and got.shape == rho.shape
    np.testing.assert_allclose(got, reference_eq4(rho, dense, mu, evap, cap), rtol=1e-5, atol=1e-6)
    if cap is not None:
        assert got.max() <= cap
        assert np.count_nonzero(got == np.float32(cap)) > 0  # the cap was active in this case
    # the input is never modified
    rho2, *_ = _random_case(seed)
    np.testing.assert_array_equal(rho, rho2)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("cap", [None, 2.0])
def test_eq4_dense_deposit_matches_loop(seed, cap):
    rho, _, mu, evap = _random_case(seed + 10)
    rng = np.random.default_rng(seed + 100)
    dep = (rng.random(rho.shape) * 2.0).astype(np.float32)
    dep[rng.random(rho.shape) < 0.5] = 0.0
    got = diffuse_evaporate(rho, dep, mu, evap, cap)
    np.testing.assert_allclose(got, reference_eq4(rho, dep, mu, evap, cap), rtol=1e-5, atol=1e-6)


def test_eq4_sparse_deposit_with_per_index_amounts():
    rho, cells, mu, evap = _random_case(7)
    amounts = np.linspace(0.1, 2.0, cells.size)
    dense = np.zeros(rho.shape)
    np.add.at(dense.reshape(-1), cells, amounts)
    got = diffuse_evaporate(rho, (cells, amounts), mu, evap, None)
    np.testing.assert_allclose(got, reference_eq4(rho, dense, mu, evap, None), rtol=1e-5, atol=1e-6)


def test_eq4_on_an_empty_field():
    rho = np.zeros((10, 10), dtype=np.float32)
    np.testing.assert_array_equal(diffuse_evaporate(rho, None, 0.3, 0.9), 0)
    np.testing.assert_array_equal(diffuse_evaporate(rho, (np.zeros(0, dtype=np.int64), 1.0), 0.3, 0.9), 0)
    # a single deposit on an empty field: only that cell, scaled by evap (diffusion acts next tick)
    got = diffuse_evaporate(rho, (np.array([3 * 10 + 4]), 2.0), 0.3, 0.9)
    assert got[3, 4] == pytest.approx(1.8)
    assert np.count_nonzero(got) == 1
    # one more tick: the mass spreads mu/8 to each of the 8 neighbours
    nxt = diffuse_evaporate(got, None, 0.4, 1.0)
    assert nxt[3, 4] == pytest.approx(1.8 * 0.6)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                assert nxt[3 + dy, 4 + dx] == pytest.approx(1.8 * 0.4 / 8)
    assert np.count_nonzero(nxt) == 9


def test_neighbour_sum_matches_loop_on_a_non_square_array():
    rng = np.random.default_rng(5)
    a = rng.random((6, 11))
    ref = reference_eq4(a, np.zeros_like(a), 1.0, 1.0, None) * 8.0  # mu = 1: only the neighbour sum
    np.testing.assert_allclose(neighbour_sum(a), ref, rtol=1e-12, atol=1e-12)


_fields = arrays(np.float32, st.tuples(st.integers(3, 14), st.integers(3, 14)),
                 elements=st.floats(0.0, 10.0, width=32))


# Found by Hypothesis on a random draw: the old box sum (a shift wrapping across row ends, undone by a
# subtraction) lost the 1e-9 beside the 1.0 and the update went to -9.8e-12.
_SMALL_BESIDE_LARGE = np.array([[1e-9, 1e-9, 1e-9, 1.0], [1e-9] * 4, [1e-9] * 4], dtype=np.float32)


@settings(max_examples=200, deadline=None)
@given(rho=_fields, mu=st.floats(0.0, 1.0), ticks=st.integers(1, 8), reflect=st.booleans())
@example(rho=_SMALL_BESIDE_LARGE, mu=0.9375, ticks=2, reflect=False)
def test_diffusion_never_creates_mass(rho, mu, ticks, reflect):
    total = float(rho.astype(np.float64).sum())
    for _ in range(ticks):
        rho = diffuse_evaporate(rho, None, mu, 1.0, reflect=reflect)
        assert np.all(rho >= 0)
        new_total = float(rho.astype(np.float64).sum())
        assert new_total <= total * (1 + 1e-5) + 1e-5
        total = new_total


@settings(max_examples=60, deadline=None)
@given(rho=_fields, mu=st.floats(0.0, 1.0))
def test_diffusion_conserves_mass_away_from_borders(rho, mu):
    rho = rho.copy()
    rho[0, :] = rho[-1, :] = 0
    rho[:, 0] = rho[:, -1] = 0
    total = float(rho.astype(np.float64).sum())
    out = diffuse_evaporate(rho, None, mu, 1.0)
    assert float(out.astype(np.float64).sum()) == pytest.approx(total, rel=1e-5, abs=1e-4)


@settings(max_examples=40, deadline=None)
@given(rho=_fields, mu=st.floats(0.0, 1.0), evap=st.floats(0.01, 0.99))
def test_evaporation_scales_the_total_without_border_loss(rho, mu, evap):
    rho = rho.copy()
    rho[0, :] = rho[-1, :] = 0
    rho[:, 0] = rho[:, -1] = 0
    total = float(rho.astype(np.float64).sum())
    out = diffuse_evaporate(rho, None, mu, evap)
    assert float(out.astype(np.float64).sum()) == pytest.approx(evap * total, rel=1e-5, abs=1e-4)


def test_mass_leaves_only_through_the_border():
    rho = np.zeros((7, 7), dtype=np.float32)
    rho[0, 3] = 8.0  # a border cell (not a corner): 3 of its 8 neighbours are off the grid
    out = diffuse_evaporate(rho, None, 0.5, 1.0)
    assert float(out.sum()) == pytest.approx(8.0 - 8.0 * 0.5 * 3 / 8)
    rho = np.zeros((7, 7), dtype=np.float32)
    rho[0, 0] = 8.0  # a corner: 5 of 8 neighbours are off the grid
    out = diffuse_evaporate(rho, None, 0.5, 1.0)
    assert float(out.sum()) == pytest.approx(8.0 - 8.0 * 0.5 * 5 / 8)
