"""Policies that use the shared Q-network: pure MADQN (``rl``) and the HG-MADQN fusion (``hg``).

Algorithm 1 of the paper, per drone and tick: with probability lambda take the RL action (epsilon-greedy
on Q), otherwise the heuristic argmax.  lambda = 1 is pure MADQN, lambda = 0 is the heuristic.  That is
``fusion.mode = "coin"``; the other modes (core.config.FusionConfig) decide per state or per episode:
``gated`` takes the network's greedy move where its Q-advantage over the heuristic's move exceeds a
threshold, ``score`` takes the argmax of Q + alpha x the heuristic's scores, ``episode`` draws network or
heuristic once per drone and episode.  At its limit each flies the heuristic exactly (threshold = inf,
alpha = inf, lambda = 0).  The Q-network runs in numpy (agent.qnetwork); torch is never imported here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.actions import STAY, Actions, policy_moves
from core.config import FUSION_MODES, Config
from core.counter_rng import drone_uniforms
from core.observation import Observations, features, observation_kind

from .heuristic import heuristic_scores
from .policy import STREAM_FUSION, STREAM_FUSION_EPISODE, drop_decision
from .qnetwork import NumpyQNetwork

MODELS = Path(__file__).resolve().parent.parent / "models"
DEFAULT_MODEL = MODELS / "hg-madqn.safetensors"  # Algorithm 1 (collect = hg, lambda = 0.5)
DEFAULT_RL_MODEL = MODELS / "madqn.safetensors"  # pure MADQN (collect = rl)


class FusionPolicy:
    """HG-MADQN: by default (``mode = "coin"``) the RL action with probability ``lam`` (epsilon-greedy),
    heuristic otherwise; ``gated``, ``score`` and ``episode`` as in the module's docstring."""

    def __init__(self, cfg: Config, qnet: NumpyQNetwork, lam: float, epsilon: float, name: str = "hg",
                 keep_heuristic_move: bool = False, world_moves_unused: bool = False, mode: str = "coin",
                 threshold: float = 0.0, alpha: float = 1.0):
        if not 0.0 <= lam <= 1.0:
            raise ValueError(f"lambda = {lam} is out of range; allowed [0, 1]")
        if mode not in FUSION_MODES:
            raise ValueError(f"fusion mode {mode!r} is not one of {list(FUSION_MODES)}")
        if alpha < 0:
            raise ValueError(f"fusion alpha = {alpha} must be >= 0")
        self.cfg, self.qnet, self.lam, self.epsilon, self.name = cfg, qnet, lam, epsilon, name
        self.mode, self.threshold, self.alpha = mode, float(threshold), float(alpha)
        # For a caller that steps the world in its process on these very observations and keeps no move the world
        # overrode (train's collection: agent.experience stores only core.actions.policy_moves): the network does
        # not run on the rows of drones returning or holding (about an eighth of its rows there), whose move the
        # world decides; they carry the heuristic's move (STAY where it was not computed).  The world and the
        # stored transitions stay the same bits.
        self.world_moves_unused = world_moves_unused
        self.policy_version = 0
        self.used_rl = np.zeros(0, dtype=bool)  # per drone of the last call: True where the RL action was taken
        # The heuristic's move of every drone in the last call (training's margin-loss label); with
        # keep_heuristic_move it is computed even when every drone took the RL action.
        self.keep_heuristic_move = keep_heuristic_move
        self.heuristic_move = np.zeros(0, dtype=np.int64)
        # (what the scores were read from, seed, scores) of the last guided features(): training takes the
        # features of the next tick's observations before it acts on them, and act() on those very
        # observations (the same arrays, the same seeds) reuses their scores instead of scoring every row again.
        self._scored: tuple | None = None

    @property
    def observation_kind(self) -> str:
        """The input the network was trained on (its width says which), whatever the scenario asks for."""
        return input_kind(self.cfg, self.qnet)

    def features(self, obs: Observations, seed: int | np.ndarray) -> np.ndarray:
        kind = self.observation_kind
        scores = heuristic_scores(obs, self.cfg, seed) if kind == "guided" else None
        self._scored = None if scores is None else (_scored_from(obs), seed, scores)
        return network_features(obs, kind, self.cfg, seed, scores)

    def _scores(self, obs: Observations, seed: int | np.ndarray) -> np.ndarray:
        """heuristic_scores of ``obs``, those of the last features() call when it read these very arrays (a
        link that reads the drones' own maps into observations replaces their rho arrays: scored anew)."""
        last = self._scored
        if (last is not None and all(a is b for a, b in zip(last[0], _scored_from(obs), strict=True))
                and np.array_equal(last[1], seed)):
            return last[2]
        return heuristic_scores(obs, self.cfg, seed)

    def act(self, obs: Observations, seed: int | np.ndarray) -> Actions:
        u = drone_uniforms(seed, obs.drone_id, obs.tick, 3, STREAM_FUSION)
        if self.mode in ("gated", "score"):
            return self._act_on_q(obs, seed, u)
        if self.mode == "episode":  # one draw per drone and episode: tick 0's, on a slot of its own
            use_rl = drone_uniforms(seed, obs.drone_id, 0, 1, STREAM_FUSION_EPISODE)[:, 0] < self.lam
        else:
            use_rl = u[:, 0] < self.lam
        need_heuristic = self.keep_heuristic_move or not use_rl.all()
        kind = self.observation_kind
        # The heuristic's scores, row by row, once: its move (HeuristicPolicy.act's argmax) and, for a guided
        # network, the guidance in the RL rows' input.
        scores = self._scores(obs, seed) if need_heuristic or (kind == "guided" and use_rl.any()) else None
        move = np.argmax(scores, axis=1).astype(np.int64) if need_heuristic else np.zeros(len(obs), dtype=np.int64)
        self.heuristic_move = move.copy() if need_heuristic else move
        rl_rows = use_rl & policy_moves(obs.mode) if self.world_moves_unused else use_rl
        if not need_heuristic:
            move[use_rl & ~rl_rows] = STAY
        if rl_rows.any():
            rl_seed = seed[rl_rows] if np.ndim(seed) else seed  # one seed per row: drones of several episodes
            feats = network_features(obs.rows(rl_rows), kind, self.cfg, rl_seed,
                                     None if scores is None else scores[rl_rows])
            move[rl_rows] = self.qnet.act(feats, u[rl_rows, 1], u[rl_rows, 2], self.epsilon)
        self.used_rl = use_rl
        return Actions(move.astype(np.int64), drop_decision(obs, self.cfg.drones.suppress_radius))

    def _act_on_q(self, obs: Observations, seed: int | np.ndarray, u: np.ndarray) -> Actions:
        """``gated`` and ``score``: the heuristic's scores and the network's Q-values of every row, fused per
        state; then epsilon's random moves, as the coin's RL rows take them (NumpyQNetwork.act)."""
        scores = self._scores(obs, seed)
        heuristic = np.argmax(scores, axis=1).astype(np.int64)
        move = heuristic.copy()
        rows = policy_moves(obs.mode) if self.world_moves_unused else np.ones(len(obs), dtype=bool)
        heuristic_limit = self.threshold == np.inf if self.mode == "gated" else self.alpha == np.inf
        if rows.any() and not heuristic_limit:  # at its limit the mode is the heuristic: no network to run
            rl_seed = seed[rows] if np.ndim(seed) else seed
            q = self.qnet.acting_values(network_features(obs.rows(rows), self.observation_kind, self.cfg, rl_seed,
                                                    scores[rows]))
            h = heuristic[rows]
            if self.mode == "gated":
                best = np.argmax(q, axis=1)
                advantage = q[np.arange(len(q)), best] - q[np.arange(len(q)), h]
                move[rows] = np.where(advantage > self.threshold, best, h)
            else:  # score: off-grid moves (score -inf) stay impossible, whatever alpha
                s = scores[rows]
                finite = np.isfinite(s)
                fused = np.where(finite, q + self.alpha * np.where(finite, s, 0.0), -np.inf)
                move[rows] = np.argmax(fused, axis=1)
        explore = u[:, 1] < self.epsilon
        n = self.qnet.n_actions
        move[explore] = np.minimum(np.floor(u[explore, 2] * n), n - 1).astype(np.int64)
        self.heuristic_move = heuristic
        self.used_rl = move != heuristic
        return Actions(move, drop_decision(obs, self.cfg.drones.suppress_radius))

    def reset(self) -> None:
        pass


def _scored_from(obs: Observations) -> tuple:
    """What agent.heuristic.heuristic_scores reads of ``obs``, as the objects themselves."""
    return obs.tick, obs.grid, obs.drone_id, obs.x, obs.y, obs.rho_fire, obs.rho_cov, obs.n_new, obs.drones


def input_kind(cfg: Config, qnet: NumpyQNetwork | None = None) -> str:
    """What a Q-network reads, decided here only: a network reads the input it was trained on (its width
    says which, core.observation.observation_kind); without one (a drone flying the heuristic for a
    trainer, the PettingZoo env) the scenario's ``observation.kind``."""
    return observation_kind(qnet.obs_dim) if qnet is not None else cfg.observation.kind


def network_features(obs: Observations, kind: str, cfg: Config, seed: int | np.ndarray,
                     scores: np.ndarray | None = None) -> np.ndarray:
    """The Q-network's input of ``kind`` (core.observation.features) in the episode of ``seed``.  ``guided``
    adds the scores the heuristic acts on in that episode, its tie-break included (heuristic_scores, or
    ``scores`` when the caller has them for these rows): their argmax is the heuristic's move, which the
    network can then follow exactly."""
    guide = (heuristic_scores(obs, cfg, seed) if scores is None else scores) if kind == "guided" else None
    return features(obs, kind, cfg.drones.payload, cfg.pheromone.cap, cfg.heuristic.count_radius, guide)


def load_qnet(path: str | Path | None, default: Path = DEFAULT_MODEL) -> NumpyQNetwork:
    p = Path(path) if path else default
    if not p.exists():
        raise FileNotFoundError(f"policy file {str(p)!r} does not exist; train one with `emberswarm train --out DIR` "
                                "and pass --policy DIR/policy.safetensors")
    return NumpyQNetwork.load(p)


def rl_policy(cfg: Config, qnet: NumpyQNetwork) -> FusionPolicy:
    return FusionPolicy(cfg, qnet, 1.0, cfg.train.eval_epsilon, name="rl")


def hg_policy(cfg: Config, qnet: NumpyQNetwork, lam: float | None = None) -> FusionPolicy:
    """HG-MADQN as it flies: the scenario's fusion (``[fusion]``, lambda from train.fusion_lambda)."""
    lam = cfg.train.fusion_lambda if lam is None else lam
    f = cfg.fusion
    return FusionPolicy(cfg, qnet, lam, cfg.train.eval_epsilon, name="hg", mode=f.mode, threshold=f.threshold,
                        alpha=f.alpha)
