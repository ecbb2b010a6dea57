"""The drones' experience as DQN transitions (s, a, r, s'): one rule for ``train`` and the drone process.

A drone's move of tick t becomes a transition when its policy chose it (the drone was neither returning to
base nor holding its cell: that move is the world's, not the policy's) and the same drone is observed at
tick t + 1, whose observation carries the move's reward and the next state.  A drone that is not observed
at t + 1 (its process was lost) leaves no transition.  Transitions never end an episode (done = False): the
paper's episodes stop at a tick limit, not at a terminal state.

``train`` feeds every drone of the in-process world; a drone process feeds the drones it flies, in whatever
groups their observations arrive.  Both call ``close`` with a tick's observations, then ``open`` with the
moves chosen for them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.actions import policy_moves
from core.observation import Observations

NO_TICK = -1  # a drone with no move waiting for its reward


@dataclass(frozen=True)
class Transitions:
    """M transitions, in the order of the observations that closed them."""

    drone_id: np.ndarray  # (M,) int64
    obs: np.ndarray  # (M, F) float32 features of tick t
    action: np.ndarray  # (M,) int64 move chosen at t
    reward: np.ndarray  # (M,) float32 reward of that move (in the observation of t + 1)
    next_obs: np.ndarray  # (M, F) float32 features of t + 1
    expert: np.ndarray | None  # (M,) int64 the heuristic's move at t, where ``open`` was given labels

    def __len__(self) -> int:
        return int(self.action.shape[0])


class TransitionBuilder:
    """Each drone's chosen move, waiting one tick for its reward and next state (indexed by drone id)."""

    def __init__(self) -> None:
        self._tick = np.zeros(0, dtype=np.int64)
        self._obs = np.zeros((0, 0), dtype=np.float32)
        self._action = np.zeros(0, dtype=np.int64)
        self._expert: np.ndarray | None = None

    def close(self, obs: Observations, feats: np.ndarray) -> Transitions:
        """The transitions that the observations of tick ``obs.tick`` complete (``feats``: their features)."""
        ids = np.asarray(obs.drone_id, dtype=np.int64)
        self._fit(ids, feats)
        rows = np.flatnonzero(self._tick[ids] == obs.tick - 1)
        done = ids[rows]
        out = Transitions(done, self._obs[done], self._action[done], obs.reward[rows], feats[rows],
                          None if self._expert is None else self._expert[done])
        self._tick[done] = NO_TICK
        return out

    def open(self, obs: Observations, feats: np.ndarray, move: np.ndarray, expert: np.ndarray | None = None) -> None:
        """Remember the moves chosen for the observations of tick ``obs.tick`` (``expert``: the heuristic's moves,
        to label the transitions with, as DQfD's margin loss needs)."""
        ids = np.asarray(obs.drone_id, dtype=np.int64)
        self._fit(ids, feats)
        chose = policy_moves(obs.mode)
        mine = ids[chose]
        self._tick[ids] = NO_TICK
        self._tick[mine] = obs.tick
        self._obs[mine] = feats[chose]
        self._action[mine] = move[chose]
        if expert is not None:
            if self._expert is None:
                self._expert = np.zeros(self._tick.shape[0], dtype=np.int64)
            self._expert[mine] = expert[chose]

    def clear(self) -> None:
        """Forget every waiting move (the trainer went, or the features changed width)."""
        self.__init__()

    def _fit(self, ids: np.ndarray, feats: np.ndarray) -> None:
        """Grow the per-drone arrays to the largest id; take a new feature width only with no move waiting."""
        size = max(int(ids.max()) + 1 if ids.size else 0, self._tick.shape[0])
        width = feats.shape[1]
        if width != self._obs.shape[1] and (self._tick != NO_TICK).any():
            raise ValueError(f"features of width {width}, but the waiting moves have {self._obs.shape[1]}: "
                             "clear() first")
        if size == self._tick.shape[0] and width == self._obs.shape[1]:
            return
        old = self._tick.shape[0]
        self._tick = np.concatenate([self._tick, np.full(size - old, NO_TICK, dtype=np.int64)])
        self._action = np.concatenate([self._action, np.zeros(size - old, dtype=np.int64)])
        obs = np.zeros((size, width), dtype=np.float32)
        if width == self._obs.shape[1]:
            obs[:old] = self._obs
        self._obs = obs
        if self._expert is not None:
            self._expert = np.concatenate([self._expert, np.zeros(size - old, dtype=np.int64)])
