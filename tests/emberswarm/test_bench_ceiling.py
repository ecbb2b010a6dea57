"""The ceiling a network's products set on a benchmark's rate (emberswarm.bench.ceiling)."""

import pytest

from emberswarm.bench.ceiling import blas_peak_gflop_per_s, network_ceiling


def test_the_ceiling_is_the_peak_over_the_network_work_of_a_unit():
    # 25 rows a world-tick of 1.2 MFLOP each at 120 GFLOP/s: 4,000 world-ticks/s, 4x a baseline of 1,000
    out = network_ceiling(1_200_000, rows=2500, units=100, peak_gflop_per_s=120.0, baseline_rate=1000.0,
                          unit="world_tick")
    assert out == {"flop_per_row": 1_200_000, "rows_per_world_tick": 25.0, "blas_peak_gflop_per_s": 120.0,
                   "world_ticks_per_s_ceiling": 4000.0, "ratio_ceiling": 4.0}


def test_no_network_rows_no_ceiling_and_no_units_an_error():
    out = network_ceiling(1000, rows=0, units=10, peak_gflop_per_s=50.0, baseline_rate=1.0, unit="transition")
    assert out["transitions_per_s_ceiling"] is None and out["ratio_ceiling"] is None
    with pytest.raises(ValueError, match="0 units"):
        network_ceiling(1000, rows=5, units=0, peak_gflop_per_s=50.0, baseline_rate=1.0, unit="transition")


def test_the_peak_is_a_positive_rate():
    assert blas_peak_gflop_per_s(size=64, repeats=2) > 0
