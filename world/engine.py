"""The one tick engine: observe through the map link -> act -> step with the link -> metrics.

`emberswarm sim`, the world server, the PettingZoo env and the trainer all run their ticks through
``Engine.tick``, so a stage changes in one place.  Only the act stage differs, and the caller hands it in:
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
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from comms.maps import MapLink
from core.actions import Actions
from core.config import Config
from core.observation import Observations

from .metrics import EpisodeMetrics
from .sensing import observe
from .state import WorldState, init_state
from .step import StepEvents, step

Act = Callable[[Observations], Actions]  # the act stage: this tick's observations -> every drone's actions


@dataclass
class Sim:
    """The state one tick carries: the world and the map link that feeds the drones' pheromone maps."""

    world: WorldState
    link: MapLink

    def copy(self) -> Sim:
        return Sim(self.world.copy(), copy.deepcopy(self.link))


def init_sim(cfg: Config, seed: int, *, signed: bool = False, peer: bool = True) -> Sim:
    """Episode ``seed``'s initial world and link.  ``peer = False``: the drone processes gossip among
    themselves (comms.maps.MapLink); ``signed``: link frames are counted with their signature bytes."""
    world = init_state(cfg, seed)
    return Sim(world, MapLink(cfg, seed, world.n_drones, signed=signed, peer=peer))


def observe_sim(sim: Sim, drones: np.ndarray | None = None) -> Observations:
    """What the drones (default: all) read now: their local state, with the pheromone of their map."""
    return sim.link.read(observe(sim.world, drones))


def advance(sim: Sim, actions: Actions, seed: int, inplace: bool = False) -> tuple[Sim, StepEvents]:
    """One tick of the world and its link: the map reports cross the up link inside the step, then the
    drones' maps advance (their own deposits, gossip, the world's patches coming down)."""
    s = sim if inplace else sim.copy()
    s.world, events = step(s.world, actions, seed, inplace=True, map_reports=s.link.uplink)
    s.link.after_step(s.world, events)
    return s, events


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
        self.metrics.update(events, self.sim.world)
        return Tick(obs, actions, events)

    def result(self) -> dict:
        """The per-episode record of results.json, with the link's statistics."""
        record = self.metrics.result(self.seed)
        record["link"] = self.link.finish()
        return record
