"""`emberswarm bench maps`: both kernels fly the same episode; the ratio is of the medians it reports."""

from __future__ import annotations

import pytest

from core.config import load

pytest.importorskip("numba")


@pytest.mark.usefixtures("kernel_restored")
def test_bench_maps_flies_the_same_episode_on_both_kernels():
    from emberswarm.bench.maps import run_bench

    cfg = load(None, {"world": {"grid": 30, "ticks": 20, "ignitions": 2, "ignition_min_base_distance": 10},
                      "drones": {"count": 4}})
    out = run_bench(cfg, link="mode=gossip,loss=0.3", repeats=2)
    assert out["identical"] is True
    assert len(out["seconds"]["numba"]) == len(out["seconds"]["numpy"]) == 2
    assert out["speedup_vs_numpy"] == pytest.approx(out["ms_per_tick_numpy"] / out["ms_per_tick_numba"], rel=0.02)
