"""EmberSwarm through the PettingZoo Parallel API, so other MARL libraries can train on it.

    from emberswarm.pettingzoo_env import parallel_env
    env = parallel_env(grid=100, drones=10, ticks=200)      # or config=Config(...) / scenario="file.toml"
    obs, infos = env.reset(seed=0)

Agents are ``drone_0`` ... ``drone_{N-1}``; observations are the paper's 54-dim state (Box), actions the
8 Moore moves (Discrete(8)); drops follow the paper's rule (fire within r_ext, payload and cooldown
allow).  Episodes end by truncation at ``world.ticks``.  The scenario's ``[link]`` applies (docs/COMMS.md):
the drones read the pheromone of their map mode over the degraded link; the default is the paper's perfect
shared map.  Requires the ``pettingzoo`` extra.
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from agent.learned import input_kind, network_features
from agent.policy import drop_decision
from core import config as config_mod
from core.actions import N_MOVES, STAY, Actions
from core.counter_rng import episode_seed
from core.observation import GUIDED_SCORES, OBS_DIMS, RHO_FEATURES, RHO_QUANTUM
from world.engine import Engine


class EmberSwarmParallelEnv(ParallelEnv):
    metadata = {"name": "emberswarm_v0", "render_modes": []}

    def __init__(self, cfg: config_mod.Config):
        self.cfg = cfg
        self.possible_agents = [f"drone_{i}" for i in range(cfg.drones.count)]
        self.agents: list[str] = []
        rho_hi = np.iinfo(np.uint16).max * RHO_QUANTUM / cfg.pheromone.cap
        self.kind = input_kind(cfg)  # what the agents read: observation.kind (54, 136 or 78 inputs)
        high = np.ones(OBS_DIMS[self.kind], dtype=np.float32)
        high[RHO_FEATURES] = rho_hi  # the two quantised 5x5 patches, up to the field cap
        low = np.zeros_like(high)
        if self.kind == "guided":  # the heuristic's scores are unbounded either way
            low[GUIDED_SCORES], high[GUIDED_SCORES] = -np.inf, np.inf
        self._space = spaces.Box(low=low, high=high, dtype=np.float32)
        self._engine: Engine | None = None

    @functools.cache  # noqa: B019 - PettingZoo's own idiom; spaces never change
    def observation_space(self, agent: str) -> spaces.Box:
        return self._space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Discrete:
        return spaces.Discrete(N_MOVES)

    def _observations(self) -> tuple[dict, object]:
        obs = self._engine.observe()
        feats = network_features(obs, self.kind, self.cfg, self._engine.seed)
        return {a: feats[i] for i, a in enumerate(self.agents)}, obs

    def reset(self, seed: int | None = None, options: dict | None = None):
        self._engine = Engine(self.cfg, episode_seed(self.cfg.world.seed if seed is None else seed, 0))
        self.agents = list(self.possible_agents)
        observations, self._last_obs = self._observations()
        return observations, {a: {} for a in self.agents}

    def step(self, actions: dict):
        move = np.array([int(actions.get(a, 0)) for a in self.possible_agents], dtype=np.int64)
        # the one check of a move from outside (the world's step trusts its actions; a drone's are checked
        # by the decoder where they enter the world process)
        if bad := [(a, m) for a, m in zip(self.possible_agents, move.tolist(), strict=True) if not 0 <= m <= STAY]:
            raise ValueError(f"{bad[0][0]}: move {bad[0][1]} is not in 0..{STAY}")
        r = self.cfg.drones.suppress_radius
        events = self._engine.tick(lambda obs: Actions(move, drop_decision(obs, r)), obs=self._last_obs).events
        observations, self._last_obs = self._observations()
        state = self._engine.state
        rewards = {a: float(state.reward[i]) for i, a in enumerate(self.agents)}
        done = state.tick >= self.cfg.world.ticks
        terminations = {a: False for a in self.agents}
        truncations = {a: done for a in self.agents}
        infos = {a: {"burning": events.burning} for a in self.agents}
        if done:
            infos = {a: {**infos[a], "link": self._engine.link.finish()} for a in self.agents}
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos


def parallel_env(config: config_mod.Config | None = None, scenario: str | None = None, grid: int | None = None,
                 drones: int | None = None, ticks: int | None = None, seed: int | None = None
                 ) -> EmberSwarmParallelEnv:
    """The module-level factory, as PettingZoo's own environments have."""
    cfg = config or config_mod.load(scenario)
    cfg = cfg.replace(world={k: v for k, v in {"grid": grid, "ticks": ticks, "seed": seed}.items() if v is not None},
                      drones={"count": drones} if drones is not None else {})
    return EmberSwarmParallelEnv(cfg)
