"""Episode metrics of the paper: burned cells and payload per interval, coverage, success."""

from __future__ import annotations

import numpy as np

from core.config import Config

from .state import WorldState
from .step import StepEvents


class EpisodeMetrics:
    """Accumulates per-tick events into the per-episode record of ``results.json``.

    "Burned cells per interval" counts new ignitions: a cell counts once, in the interval it ignites;
    the cells burning at t = 0 count in the first interval.
    """

    def __init__(self, cfg: Config, initial: WorldState):
        self.cfg = cfg
        self.interval = cfg.metrics.interval
        n_int = -(-cfg.world.ticks // self.interval)
        self.burned = np.zeros(n_int, dtype=np.int64)
        self.payload = np.zeros(n_int, dtype=np.int64)
        self.burned[0] = initial.ignited_total
        self.seen_fraction: list[float] = []
        self.burning: list[int] = []
        self.ticks = 0
        self.cells = initial.grid**2
        # cells seen so far: only the step marks cells seen, and its events count those it marked first
        # (StepEvents.newly_seen), so the count follows without a scan of the grid a tick
        self.seen = int(np.count_nonzero(initial.seen))

    def update(self, events: StepEvents) -> None:
        i = min(events.tick // self.interval, self.burned.size - 1)
        self.burned[i] += events.ignited
        self.payload[i] += events.drops
        self.seen += events.newly_seen
        self.seen_fraction.append(float(self.seen) / self.cells)
        self.burning.append(events.burning)
        self.ticks += 1

    def result(self, seed: int) -> dict:
        total = int(self.burned.sum())
        return {
            "seed": int(seed),
            "burned_per_interval": self.burned.tolist(),
            "payload_per_interval": self.payload.tolist(),
            "burned_total": total,
            "seen_fraction": [round(v, 6) for v in self.seen_fraction],
            "burning_per_tick": self.burning,
            "success": bool(total < self.cfg.metrics.burned_limit(self.cfg.world.grid)),
            "ticks": self.ticks,
        }


def summarise(episodes: list[dict]) -> dict:
    burned = np.array([e["burned_per_interval"] for e in episodes], dtype=np.float64)
    payload = np.array([e["payload_per_interval"] for e in episodes], dtype=np.float64)
    return {
        "burned_per_interval_mean": burned.mean(axis=0).tolist(),
        "burned_per_interval_std": burned.std(axis=0).tolist(),
        "payload_per_interval_mean": payload.mean(axis=0).tolist(),
        "burned_total_mean": float(burned.sum(axis=1).mean()),
        "success_rate": float(np.mean([e["success"] for e in episodes])),
    }
