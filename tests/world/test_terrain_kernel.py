"""The compiled smoothing of the vegetation noise (world.terrain_kernel) gives scipy's gaussian_filter, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import gaussian_filter

from core import pheromone
from core.config import Config
from core.counter_rng import generator
from world import terrain
from world.terrain_kernel import gaussian_weights, smooth_wrap

pytest.importorskip("numba")


@settings(deadline=None)  # the first example compiles the kernel (or loads it from numba's cache)
@given(st.integers(1, 40), st.integers(1, 40), st.floats(0.05, 20.0), st.floats(1e-3, 1e3), st.integers(0, 2**32 - 1))
def test_the_kernel_gives_scipys_bits(h, w, sigma, scale, seed):
    """Any grid shape, kernels longer than the grid (wrapped more than once), any scale of values."""
    noise = np.random.default_rng(seed).standard_normal((h, w)) * scale
    expected = gaussian_filter(noise, sigma, mode="wrap")
    assert np.array_equal(smooth_wrap(noise, gaussian_weights(sigma)).view(np.uint64), expected.view(np.uint64))


@pytest.mark.usefixtures("kernel_restored")
def test_the_vegetation_is_the_same_on_either_kernel():
    cfg = Config().replace(world={"grid": 64}, vegetation={"kind": "mixed", "patch_cells": 9})
    pheromone.use_kernel("numpy")
    reference = terrain.vegetation(cfg, generator(7, 3))
    pheromone.use_kernel("numba")
    assert pheromone.compiled_kernels() is not None
    compiled = terrain.vegetation(cfg, generator(7, 3))
    assert np.array_equal(compiled, reference) and len(np.unique(reference)) > 2
