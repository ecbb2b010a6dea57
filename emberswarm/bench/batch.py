"""`emberswarm bench world --batch 1,4,16,64`: world-ticks per second of B episodes flown as one batch
(world.engine.BatchEngine: one stack of worlds, one policy call a tick), each B against B = 1 in the same run.

The sizes are interleaved: round r flies every B once, so that all of them see the same state of the machine;
each size's rate is its median over the rounds.  Round r's batch of B holds the episodes of seeds
episode_seed(seed, 1000 r + k), k < B, so B = 1 flies the first episode of each round's larger batches.
BLAS runs one thread, as in the experiments' workers (a batch's larger matrix products would otherwise
take the second core, which a sweep's other worker holds).  Memory per world is measured apart
(tracemalloc slows every allocation): the peak of what a batch of B allocates over ``MEMORY_TICKS`` ticks,
divided by B, beside the stack's own arrays per world.  With a Q-network (hg, rl), ``network`` is the ceiling
that its products set (emberswarm.bench.ceiling): the rows it ran per world-tick, the same at every B, and
this machine's one-thread product rate, measured each round (the best kept).
"""

from __future__ import annotations

import time
import tracemalloc

import numpy as np

from agent.factory import make_policy
from core.config import Config
from core.counter_rng import episode_seed
from core.threads import one_blas_thread
from world.engine import BatchEngine

from .ceiling import blas_peak_gflop_per_s, network_ceiling

MEMORY_TICKS = 20


def _seeds(seed: int, round_: int, size: int) -> list[int]:
    return [episode_seed(seed, 1000 * round_ + k) for k in range(size)]


def _fly(cfg: Config, policy, seeds: list[int]) -> tuple[float, float]:
    """(seconds to set the episodes up, seconds of their ticks) of one batch."""
    t0 = time.perf_counter()
    engine = BatchEngine(cfg, seeds)
    policy.reset()
    t1 = time.perf_counter()
    for _ in range(cfg.world.ticks):
        engine.tick(policy.act)
    return t1 - t0, time.perf_counter() - t1


def _memory(cfg: Config, policy, seeds: list[int]) -> dict:
    tracemalloc.start()
    try:
        engine = BatchEngine(cfg, seeds)
        policy.reset()
        for _ in range(MEMORY_TICKS):
            engine.tick(policy.act)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return {"peak_mb_per_world": round(peak / len(seeds) / 2**20, 2),
            "peak_mb": round(peak / 2**20, 2),
            "stack_mb_per_world": round(engine.worlds.bytes_per_world() / 2**20, 2)}


def run_batch_bench(cfg: Config, sizes: list[int], algo: str = "hg", repeats: int = 3, seed: int = 0,
                    policy_path: str | None = None) -> dict:
    with one_blas_thread():
        return _bench(cfg, sizes, algo, repeats, seed, policy_path)


def _bench(cfg: Config, sizes: list[int], algo: str, repeats: int, seed: int, policy_path: str | None) -> dict:
    policy = make_policy(algo, cfg, policy_path=policy_path)
    _fly(cfg.replace(world={"ticks": 3}), policy, [seed])  # loads the compiled kernel, warms the caches
    rates: dict[int, list[float]] = {b: [] for b in sizes}
    setup: dict[int, list[float]] = {b: [] for b in sizes}
    qnet = getattr(policy, "qnet", None)
    rows_before = 0 if qnet is None else qnet.rows_evaluated
    peak = 0.0
    for r in range(repeats):
        for b in sizes:
            s_setup, s_ticks = _fly(cfg, policy, _seeds(seed, r, b))
            rates[b].append(b * cfg.world.ticks / s_ticks)
            setup[b].append(s_setup / b)
        if qnet is not None:
            peak = max(peak, blas_peak_gflop_per_s())
    base = float(np.median(rates[sizes[0]]))
    network = None if qnet is None else network_ceiling(
        qnet.flop_per_row, qnet.rows_evaluated - rows_before, repeats * sum(sizes) * cfg.world.ticks, peak, base,
        "world_tick")
    return {
        "algo": algo, "grid": cfg.world.grid, "drones": cfg.drones.count, "ticks": cfg.world.ticks,
        "repeats": repeats, "baseline_batch": sizes[0], "blas_threads": 1,
        "batches": [{"batch": b,
                     "world_ticks_per_s": round(float(np.median(rates[b])), 1),
                     "world_ticks_per_s_all": [round(v, 1) for v in rates[b]],
                     "ratio_to_baseline": round(float(np.median(rates[b])) / base, 2),
                     "setup_s_per_world": round(float(np.median(setup[b])), 4),
                     **_memory(cfg.replace(world={"ticks": MEMORY_TICKS}), policy, _seeds(seed, 0, b))}
                    for b in sizes],
        "network": network,
    }
