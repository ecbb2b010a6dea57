"""The policy interface: observations of M drones in, their actions out.

A policy sees only what a drone sees (core.observation.Observations) and draws its random numbers
from the drone's own counter-based stream keyed by (episode seed, drone id, tick), so one drone in
its own process acts exactly as it does inside the vectorised in-process simulator.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from core.actions import Actions
from core.observation import Observations
from core.windows import inner

# Slots of the per-drone random stream, one per user, so that policies never share draws.
STREAM_HEURISTIC = 0
STREAM_LEVY = 1
STREAM_FUSION = 2
STREAM_FUSION_EPISODE = 3  # fusion.mode = episode: one draw per drone and episode (tick 0's)


class Policy(Protocol):
    name: str

    def act(self, obs: Observations, seed: int | np.ndarray) -> Actions:
        """Actions for the drones in ``obs`` at tick ``obs.tick`` of the episode keyed by ``seed``."""
        ...

    def reset(self) -> None:
        """Forget per-drone memory (a new episode)."""
        ...


def drop_decision(obs: Observations, suppress_radius: int) -> np.ndarray:
    """Drop when fire is within the suppression radius and payload and cooldown allow."""
    fire_near = inner(obs.burning, suppress_radius).any(axis=(1, 2))
    return fire_near & (obs.payload > 0) & (obs.cooldown == 0)


class NoDrones:
    """The reference: the fire alone (the simulator runs it with zero drones)."""

    name = "none"

    def act(self, obs: Observations, seed: int | np.ndarray) -> Actions:
        return Actions.stay(len(obs))

    def reset(self) -> None:
        pass
