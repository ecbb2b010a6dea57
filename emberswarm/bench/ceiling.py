"""How fast the Q-network's products alone would let a run go: the ceiling of a benchmark's rate.

A run whose policy asks the network for ``rows`` observations per unit of work (a world-tick, a transition)
cannot go faster than this machine's matrix products allow, whatever else it does: at most
``peak / (rows * flop_per_row)`` units a second, where ``peak`` is the rate of one large float32 product on
the BLAS threads the run has, measured in the same run.  Batching worlds stacks their rows into larger
products, which at best reach that peak; it cannot remove them, since every row's Q-values are computed
with the same bits as alone.  ``ratio_ceiling``: that rate over the run's baseline rate, the largest ratio any
batch size could show (reached only if everything but the network were free).
"""

from __future__ import annotations

import time

import numpy as np

PEAK_SIZE = 1024  # a square product large enough for the BLAS kernel's best rate, small enough to take ~20 ms
PEAK_REPEATS = 5


def blas_peak_gflop_per_s(size: int = PEAK_SIZE, repeats: int = PEAK_REPEATS) -> float:
    """The best rate of a ``size`` x ``size`` float32 product over ``repeats`` (after one warm-up), in GFLOP/s,
    on the BLAS threads of the calling context (the benchmarks call it inside ``one_blas_thread``)."""
    rng = np.random.default_rng(0)
    a = rng.random((size, size), dtype=np.float32)
    b = rng.random((size, size), dtype=np.float32)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - start)
    return 2 * size**3 / best / 1e9


def network_ceiling(flop_per_row: int, rows: int, units: float, peak_gflop_per_s: float, baseline_rate: float,
                    unit: str) -> dict:
    """The ceiling of a run whose network ran ``rows`` observations over ``units`` units of work (its JSON part:
    ``flop_per_row``, ``rows_per_<unit>``, ``blas_peak_gflop_per_s``, ``<unit>s_per_s_ceiling``,
    ``ratio_ceiling`` to ``baseline_rate``; the last two None when no row ran)."""
    if units <= 0 or rows < 0:
        raise ValueError(f"a ceiling needs units > 0 and rows >= 0, got {units} units and {rows} rows")
    per_unit = rows / units
    ceiling = None if per_unit == 0 else peak_gflop_per_s * 1e9 / (per_unit * flop_per_row)  # None: no network
    return {"flop_per_row": int(flop_per_row), f"rows_per_{unit}": round(per_unit, 3),
            "blas_peak_gflop_per_s": round(peak_gflop_per_s, 1),
            f"{unit}s_per_s_ceiling": None if ceiling is None else round(ceiling, 1),
            "ratio_ceiling": None if ceiling is None else round(ceiling / baseline_rate, 2)}
