"""The in-process simulator: the pure world core and a policy in one loop, all drones vectorised."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agent.policy import Policy
from core.config import Config
from core.counter_rng import episode_seed
from protocol.link import merge_stats
from world.commands import COMMAND_NAMES, apply_command
from world.engine import Engine
from world.metrics import summarise
from world.state import WorldState
from world.step import StepEvents


@dataclass
class Episode:
    record: dict  # the per-episode entry of results.json
    final: WorldState
    ticks_per_s: float


def config_for_algo(cfg: Config, algo: str) -> Config:
    """``none`` is the fire alone: the same scenario with zero drones."""
    return cfg.replace(drones={"count": 0}) if algo == "none" else cfg


Commands = dict[int, list[tuple[int, str]]]  # tick -> [(drone id, world.commands name)], applied before it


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


def run_episode(cfg: Config, policy: Policy, seed: int,
                on_tick: Callable[[WorldState, StepEvents], None] | None = None,
                commands: Commands | None = None) -> Episode:
    engine = Engine(cfg, seed)
    policy.reset()
    start = time.perf_counter()
    for _ in range(cfg.world.ticks):
        state = engine.state
        for drone, name in (commands or {}).get(state.tick, ()):
            why = apply_command(state, drone, name)  # where the world server applies them: before observing
            if why is not None:
                raise ValueError(f"tick {state.tick}: drone {drone} {name} could not be applied here: {why}")
        events = engine.tick(lambda obs: policy.act(obs, seed)).events
        if on_tick is not None:
            on_tick(engine.state, events)
    elapsed = time.perf_counter() - start
    return Episode(engine.result(), engine.state, cfg.world.ticks / max(elapsed, 1e-9))


def run(cfg: Config, algo: str, policy: Policy, episodes: int, base_seed: int,
        progress: Callable[[int, int, dict], None] | None = None,
        on_tick: Callable[[WorldState, StepEvents], None] | None = None,
        commands: Commands | None = None) -> tuple[dict, WorldState | None]:
    """Run ``episodes`` episodes; episode k uses episode_seed(base_seed, k), and ``commands`` (ground-station
    commands by tick, as `run` wrote them) apply in each.  Returns (results, last state)."""
    records, rates, final = [], [], None
    for k in range(episodes):
        ep = run_episode(cfg, policy, episode_seed(base_seed, k), on_tick, commands)
        records.append(ep.record)
        rates.append(ep.ticks_per_s)
        final = ep.final
        if progress is not None:
            progress(k, episodes, ep.record)
    results = {
        "config": cfg.to_dict(),
        "algo": algo,
        "episodes": records,
        "summary": summarise(records) if records else {},
        "map_mode": cfg.link.mode,
        "link": merge_stats([r["link"] for r in records]),
        "timing": {"ticks_per_s": float(np.median(rates)) if rates else 0.0},
    }
    return results, final


def save_state(path, state: WorldState) -> None:
    """The final world as ``final.npz`` (the CLI contract: array names and dtypes are fixed)."""
    np.savez_compressed(
        path, state=state.cells.astype(np.uint8), rho_fire=state.rho_fire.astype(np.float32),
        rho_cov=state.rho_cov.astype(np.float32), seen=state.seen.astype(bool),
        elevation=state.static.elevation, vegetation=state.static.vegetation,
        drone_xy=np.stack([state.x, state.y], axis=1).astype(np.int64).reshape(-1, 2),
        tick=np.int64(state.tick))
