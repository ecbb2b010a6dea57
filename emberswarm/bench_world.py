"""`emberswarm bench world`: the world step against a memory-bandwidth floor measured in the same run."""

from __future__ import annotations

import time

import numpy as np

from agent.heuristic import HeuristicPolicy
from core.config import Config
from world.fire import BURNING
from world.sensing import observe
from world.state import init_state
from world.step import step

BURNING_BINS = (0, 50, 150, 300, 500)  # lower edges of the burning-cell bins; the last is open


def _median_ms(samples: list[float]) -> float:
    return float(np.median(samples) * 1e3)


def by_burning(step_s: list[float], burning: list[int], edges: tuple[int, ...] = BURNING_BINS) -> list[dict]:
    """The step's median and p90 per bin of burning cells at the start of the tick (bins with ticks only)."""
    t, b = np.asarray(step_s) * 1e3, np.asarray(burning)
    out = []
    for lo, hi in zip(edges, (*edges[1:], None), strict=True):
        sel = (b >= lo) & (b < hi) if hi is not None else b >= lo
        if sel.any():
            out.append({"burning_lo": lo, "burning_hi": hi, "ticks": int(sel.sum()),
                        "ms_median": round(float(np.median(t[sel])), 4),
                        "ms_p90": round(float(np.percentile(t[sel], 90)), 4)})
    return out


def run_bench(cfg: Config, seed: int = 0) -> dict:
    """Median step time (drones, sensing, rewards, observations; no policy), heuristic ticks/s end to
    end, and the time to copy every state array once."""
    ticks = cfg.world.ticks
    policy = HeuristicPolicy(cfg)
    # Record a heuristic episode's actions first, so the timed world steps replay realistic moves.
    state = init_state(cfg, seed)
    recorded = []
    start = time.perf_counter()
    for _ in range(ticks):
        actions = policy.act(observe(state), seed)
        recorded.append(actions)
        state, _ = step(state, actions, seed, inplace=True)
    sim_ticks_per_s = ticks / (time.perf_counter() - start)

    state = init_state(cfg, seed)
    step_s, copy_s, burning = [], [], []
    for actions in recorded:
        burning.append(int(np.count_nonzero(state.cells == BURNING)))
        t0 = time.perf_counter()
        state, _ = step(state, actions, seed, inplace=True)
        observe(state)
        t1 = time.perf_counter()
        state.copy()
        t2 = time.perf_counter()
        step_s.append(t1 - t0)
        copy_s.append(t2 - t1)
    step_ms, copy_ms = _median_ms(step_s), _median_ms(copy_s)
    return {
        "grid": cfg.world.grid, "drones": cfg.drones.count, "ticks": ticks,
        "ms_per_tick_median": round(step_ms, 4),
        "ms_per_tick_p90": round(float(np.percentile(step_s, 90) * 1e3), 4),
        "sim_ticks_per_s": round(sim_ticks_per_s, 1),
        "copy_ms": round(copy_ms, 4),
        "ratio_to_copy": round(step_ms / copy_ms, 2) if copy_ms > 0 else None,
        "by_burning": by_burning(step_s, burning),
    }

