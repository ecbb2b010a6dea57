"""`emberswarm sim`: episodes of the pure world core and a policy in one process, all drones vectorised
(world.episode flies each), and the ground-station commands of a `run` to replay in them."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from agent.policy import Policy
from core.config import Config
from core.counter_rng import episode_seed
from world.commands import COMMAND_NAMES
from world.episode import Commands, results_record, run_batch, run_episode
from world.state import WorldState
from world.step import StepEvents

from .sweep import check_batch


def config_for_algo(cfg: Config, algo: str) -> Config:
    """``none`` is the fire alone: the same scenario with zero drones."""
    return cfg.replace(drones={"count": 0}) if algo == "none" else cfg


def load_commands(path: str | Path) -> Commands:
    """A DIR/commands.jsonl of `emberswarm run` (one {"tick", "drone", "command"} object per line)."""
    out: Commands = {}
    for n, line in enumerate(Path(path).read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            c = json.loads(line)
            tick, drone, name = c["tick"], c["drone"], c["command"]
            if not (isinstance(tick, int) and tick >= 0 and isinstance(drone, int) and name in COMMAND_NAMES):
                raise ValueError
        except (ValueError, KeyError, TypeError):
            raise ValueError(f"{path}:{n}: not a command {{\"tick\": int >= 0, \"drone\": int, \"command\": "
                             f"{' | '.join(COMMAND_NAMES)}}}: {line[:80]!r}") from None
        out.setdefault(tick, []).append((drone, name))
    return out


def run(cfg: Config, algo: str, policy: Policy, episodes: int, base_seed: int,
        progress: Callable[[int, int, dict], None] | None = None,
        on_tick: Callable[[WorldState, StepEvents], None] | None = None,
        commands: Commands | None = None, batch: int = 1) -> tuple[dict, WorldState | None]:
    """Run ``episodes`` episodes; episode k uses episode_seed(base_seed, k), and ``commands`` (ground-station
    commands by tick, as `run` wrote them) apply in each.  ``batch`` episodes fly at once (world.episode.run_batch;
    with commands, one at a time): the same records either way.  Returns (results, last state)."""
    check_batch(batch)
    records, rates, final = [], [], None
    seeds = [episode_seed(base_seed, k) for k in range(episodes)]
    size = 1 if commands else batch
    for first in range(0, episodes, size):
        chunk = seeds[first:first + size]
        eps = [run_episode(cfg, policy, chunk[0], on_tick, commands)] if size == 1 else \
            run_batch(cfg, policy, chunk, on_ticks=[on_tick] * len(chunk))
        for k, ep in enumerate(eps, start=first):
            records.append(ep.record)
            rates.append(ep.ticks_per_s)
            final = ep.final
            if progress is not None:
                progress(k, episodes, ep.record)
    timing = {"ticks_per_s": float(np.median(rates)) if rates else 0.0, "batch": size}
    return results_record(cfg, algo, records, timing), final
