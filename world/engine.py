"""The one tick engine: observe through the map link -> act -> step with the link -> metrics.

`emberswarm sim`, the world server, the PettingZoo env and the trainer all run their ticks through
``Engine.tick``, so a stage changes in one place (:class:`BatchEngine` runs the same stages on many
episodes at once, one stack of worlds, world.worlds).  Only the act stage differs, and the caller hands it in:
a policy in-process, the Zenoh round trip in the world server, the learner's epsilon-greedy in the
trainer, the agents' chosen moves in the PettingZoo env.

``Sim`` is what a tick carries: the world and its map link (the drones' own maps, the messages in
flight, the link's statistics).  ``advance(sim, actions, seed)`` is pure: it returns a new Sim and leaves
its input alone, unless the caller asks for ``inplace`` (the engine does, to avoid copying a 300x300
world every tick).  With a perfect link the link is a no-op and the world evolves exactly as
``world.step.step`` alone.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from comms.maps import MapLink
from core.actions import Actions
from core.config import Config
from core.counter_rng import warm_uniforms
from core.observation import Observations
from core.pheromone import warm_kernel

from .fire import warm_spread_kernel
from .metrics import EpisodeMetrics
from .sensing import observe, observe_worlds, warm_sensing_kernels
from .state import WorldState, init_state
from .step import StepEvents, step_worlds
from .terrain import smooth
from .worlds import Worlds

Act = Callable[[Observations], Actions]  # the act stage: this tick's observations -> every drone's actions
# the act stage of many episodes: their drones' observations and each row's episode seed -> the drones' actions
BatchAct = Callable[[Observations, np.ndarray], Actions]


@dataclass
class Sim:
    """The state one tick carries: the world and the map link that feeds the drones' pheromone maps."""

    world: WorldState
    link: MapLink

    def copy(self) -> Sim:
        return Sim(self.world.copy(), copy.deepcopy(self.link))


def warm_kernels() -> None:
    """Load the compiled kernels (Eq. 4, the fire, the sensing, the terrain's smoothing, the drones' uniforms) now:
    about a second each the first time in a process, which a tick must not spend (a drone process or the world
    server would miss its deadline), nor a benchmark's clock."""
    warm_kernel()
    warm_spread_kernel()
    warm_sensing_kernels()
    smooth(np.zeros((1, 1)), 1.0)
    warm_uniforms()


def init_sim(cfg: Config, seed: int, *, signed: bool = False, peer: bool = True) -> Sim:
    """Episode ``seed``'s initial world and link.  ``peer = False``: the drone processes gossip among
    themselves (comms.maps.MapLink); ``signed``: link frames are counted with their signature bytes."""
    warm_kernels()
    world = init_state(cfg, seed)
    return Sim(world, MapLink(cfg, seed, world.n_drones, signed=signed, peer=peer))


def observe_sim(sim: Sim, drones: np.ndarray | None = None) -> Observations:
    """What the drones (default: all) read now: their local state, with the pheromone of their map."""
    return sim.link.read(observe(sim.world, drones))


def advance(sim: Sim, actions: Actions, seed: int, inplace: bool = False) -> tuple[Sim, StepEvents]:
    """One tick of the world and its link: the map reports cross the up link inside the step, then the
    drones' maps advance (their own deposits, gossip, the world's patches coming down)."""
    s = sim if inplace else sim.copy()
    (events,) = advance_worlds(Worlds.view(s.world), [s], actions, [seed])
    return s, events


def advance_worlds(worlds: Worlds, sims: list[Sim], actions: Actions, seeds: Sequence[int]) -> list[StepEvents]:
    """:func:`advance` of every Sim of a stack at once, in place (``worlds`` stacks ``sims``' worlds)."""
    events = step_worlds(worlds, actions, seeds, [s.link.uplink for s in sims])
    for sim, ev in zip(sims, events, strict=True):
        sim.link.after_step(sim.world, ev)
    return events


@dataclass
class Tick:
    """One tick as the engine ran it: what the drones read, what they did, what happened."""

    obs: Observations
    actions: Actions
    events: StepEvents


class Engine:
    """One episode: its Sim, its seed and its metrics."""

    def __init__(self, cfg: Config, seed: int, *, signed: bool = False, peer: bool = True) -> None:
        self.cfg, self.seed = cfg, int(seed)
        self.sim = init_sim(cfg, self.seed, signed=signed, peer=peer)
        self.metrics = EpisodeMetrics(cfg, self.sim.world)

    @property
    def state(self) -> WorldState:
        return self.sim.world

    @property
    def link(self) -> MapLink:
        return self.sim.link

    def observe(self, drones: np.ndarray | None = None) -> Observations:
        return observe_sim(self.sim, drones)

    def tick(self, act: Act, drones: np.ndarray | None = None, obs: Observations | None = None) -> Tick:
        """Observe ``drones`` (default: all; ``obs`` = the observations the caller already took this tick),
        act, advance, count.  The world may be changed between ticks (ground-station commands, membership),
        never during one."""
        obs = self.observe(drones) if obs is None else obs
        actions = act(obs)
        self.sim, events = advance(self.sim, actions, self.seed, inplace=True)
        self.metrics.update(events)
        return Tick(obs, actions, events)

    def result(self) -> dict:
        """The per-episode record of results.json, with the link's statistics."""
        record = self.metrics.result(self.seed)
        record["link"] = self.link.finish()
        return record


class BatchEngine:
    """Many episodes of one scenario, each with its own seed, advanced together: one stack of worlds
    (world.worlds) observed, acted on and stepped at once, each episode with its own map link and metrics.
    Every episode evolves exactly as it does alone in an :class:`Engine`; ``finish`` takes finished episodes
    out of the stack (episodes may end at different ticks)."""

    def __init__(self, cfg: Config, seeds: Sequence[int], ticks: Sequence[int] | None = None) -> None:
        """``ticks[b]``: episode b's length, which its metrics count in (default: the scenario's)."""
        if len(seeds) == 0:
            raise ValueError("a batch needs at least one episode seed")
        self.cfg = cfg
        self.seeds = np.array([int(s) for s in seeds], dtype=np.int64)
        self.sims = [init_sim(cfg, int(s)) for s in self.seeds]
        lengths = [cfg.world.ticks] * len(seeds) if ticks is None else ticks
        self.metrics = [EpisodeMetrics(cfg if t == cfg.world.ticks else cfg.replace(world={"ticks": int(t)}), sim.world)
                        for sim, t in zip(self.sims, lengths, strict=True)]
        self.worlds = Worlds.stack([sim.world for sim in self.sims])
        self._own_maps = any(sim.link.own_maps for sim in self.sims)

    @property
    def running(self) -> list[int]:
        """The episodes still in the stack (indices into ``seeds``)."""
        return self.worlds.ids.tolist()

    def observe(self) -> Observations:
        obs = observe_worlds(self.worlds)
        if not self._own_maps:
            return obs
        nd = self.worlds.n_drones  # each episode's drones read their own maps, through its link
        return Observations.concat([self.sims[e].link.read(obs.rows(slice(i * nd, (i + 1) * nd)))
                                    for i, e in enumerate(self.running)])

    def tick(self, act: BatchAct, obs: Observations | None = None) -> list[StepEvents]:
        """Observe (``obs``: what the caller already observed this tick), act, advance and count every running
        episode; their events, in ``running`` order."""
        running = self.running
        obs = self.observe() if obs is None else obs
        actions = act(obs, np.repeat(self.seeds[running], self.worlds.n_drones))
        events = advance_worlds(self.worlds, [self.sims[e] for e in running], actions, self.seeds[running])
        for e, ev in zip(running, events, strict=True):
            self.metrics[e].update(ev)
        return events

    def finish(self, episodes: Sequence[int]) -> None:
        """Take ``episodes`` out of the stack (their worlds keep their last state)."""
        done = set(episodes)
        keep = [i for i, e in enumerate(self.running) if e not in done]
        for e in done:  # their own arrays again, not views that keep the whole stack alive
            self.sims[e].world = self.sims[e].world.copy()
        if keep:
            self.worlds = self.worlds.keep(keep)

    def result(self, episode: int) -> dict:
        """Episode ``episode``'s record of results.json (:meth:`Engine.result`)."""
        record = self.metrics[episode].result(int(self.seeds[episode]))
        record["link"] = self.sims[episode].link.finish()
        return record
