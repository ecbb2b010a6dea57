"""One episode, whoever flies it, and the records it leaves.

`emberswarm sim`, every experiment and `train`'s evaluations fly their episodes through
:func:`run_episode`, or many at once through :func:`run_batch` (the same records, bit for bit); the world
server, whose act stage is the Zenoh round trip, writes the same
``results.json`` schema through :func:`results_record` and the same ``final.npz`` arrays through :func:`final_arrays`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from comms.link import merge_stats
from core.actions import Actions
from core.config import Config
from core.observation import Observations

from .commands import apply_command
from .engine import BatchEngine, Engine
from .metrics import summarise
from .state import WorldState
from .step import StepEvents

Commands = dict[int, list[tuple[int, str]]]  # tick -> [(drone id, world.commands name)], applied before it


class Actor(Protocol):
    """What flies an episode: every drone's actions from this tick's observations (agent.policy.Policy)."""

    def reset(self) -> None: ...

    def act(self, obs: Observations, seed: int | np.ndarray) -> Actions: ...


@dataclass
class Episode:
    record: dict  # the per-episode entry of results.json
    final: WorldState
    ticks_per_s: float


def run_episode(cfg: Config, policy: Actor, seed: int,
                on_tick: Callable[[WorldState, StepEvents], None] | None = None,
                commands: Commands | None = None) -> Episode:
    """Episode ``seed`` flown by ``policy`` on the tick engine; ``commands`` (ground-station commands by
    tick, as `run` wrote them) apply before each tick's observations, where the world server applies them."""
    engine = Engine(cfg, seed)
    policy.reset()
    start = time.perf_counter()
    for _ in range(cfg.world.ticks):
        state = engine.state
        for drone, name in (commands or {}).get(state.tick, ()):
            why = apply_command(state, drone, name)
            if why is not None:
                raise ValueError(f"tick {state.tick}: drone {drone} {name} could not be applied here: {why}")
        events = engine.tick(lambda obs: policy.act(obs, seed)).events
        if on_tick is not None:
            on_tick(engine.state, events)
    elapsed = time.perf_counter() - start
    return Episode(engine.result(), engine.state, cfg.world.ticks / max(elapsed, 1e-9))


def run_batch(cfg: Config, policy: Actor, seeds: Sequence[int], ticks: Sequence[int] | None = None,
              on_ticks: Sequence[Callable[[WorldState, StepEvents], None] | None] | None = None) -> list[Episode]:
    """Episodes ``seeds`` flown by ``policy`` as one batch (world.engine.BatchEngine); episode b lasts
    ``ticks[b]`` ticks (default: the scenario's).  Each gives exactly the Episode that
    ``run_episode(cfg.replace(world={"ticks": ticks[b]}), policy, seeds[b])`` gives, but for its ticks_per_s:
    the batch's, every episode's ticks over the batch's time.  The policy acts on every running episode's
    drones in one call, with each row's episode seed; ``on_ticks[b]`` (run_episode's ``on_tick``) sees episode
    b's world and events after each of its ticks."""
    lengths = [cfg.world.ticks] * len(seeds) if ticks is None else [int(t) for t in ticks]
    if len(lengths) != len(seeds):
        raise ValueError(f"{len(seeds)} episode seeds but {len(lengths)} episode lengths")
    if any(t < 0 for t in lengths):
        raise ValueError(f"episode lengths must be >= 0 ticks, got {lengths}")
    hooks = [None] * len(seeds) if on_ticks is None else list(on_ticks)
    if len(hooks) != len(seeds):
        raise ValueError(f"{len(seeds)} episode seeds but {len(hooks)} on_ticks hooks")
    engine = BatchEngine(cfg, seeds, lengths)
    policy.reset()
    records: dict[int, dict] = {}
    start = time.perf_counter()
    tick = 0
    while True:
        ended = [e for e in engine.running if lengths[e] == tick]
        if ended:
            engine.finish(ended)
            records.update((e, engine.result(e)) for e in ended)
        if len(records) == len(seeds):
            break
        running = engine.running
        events = engine.tick(policy.act)
        for e, ev in zip(running, events, strict=True):
            if hooks[e] is not None:
                hooks[e](engine.sims[e].world, ev)
        tick += 1
    rate = sum(lengths) / max(time.perf_counter() - start, 1e-9)
    return [Episode(records[e], engine.sims[e].world, rate) for e in range(len(seeds))]


def results_record(cfg: Config, algo: str, records: list[dict], timing: dict) -> dict:
    """The results.json (sim) / summary.json (run) object of some episodes: the scenario, each episode's
    record, their summary, the link's statistics merged; ``timing`` as the runner measured it."""
    return {
        "config": cfg.to_dict(),
        "algo": algo,
        "episodes": records,
        "summary": summarise(records) if records else {},
        "map_mode": cfg.link.mode,
        "link": merge_stats([r["link"] for r in records]),
        "timing": timing,
    }


def final_arrays(state: WorldState) -> dict[str, np.ndarray]:
    """The final world as ``final.npz`` holds it (the CLI contract: array names and dtypes are fixed); the
    file is written by the process that asked for it (``np.savez_compressed(path, **final_arrays(state))``:
    `sim --save-state`, the world node), so world/ does no I/O."""
    return {"state": state.cells.astype(np.uint8), "rho_fire": state.rho_fire.astype(np.float32),
            "rho_cov": state.rho_cov.astype(np.float32), "seen": state.seen.astype(bool),
            "elevation": state.static.elevation, "vegetation": state.static.vegetation,
            "drone_xy": np.stack([state.x, state.y], axis=1).astype(np.int64).reshape(-1, 2),
            "tick": np.int64(state.tick)}
