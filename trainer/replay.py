"""The shared replay buffer of MADQN (CTDE: every drone's transitions go into one buffer).

A numpy ring buffer of ``(obs, action, reward, next_obs, done, expert)``, where ``expert`` is the
heuristic's move in ``obs`` (the label of DQfD's large-margin loss; -1 where none was recorded).
Once full, each new transition overwrites the oldest one.  ``done`` means *terminal* (no bootstrapping
from ``next_obs``); an episode that stops at the tick limit is a truncation, so its last transitions should be
stored with ``done = False`` and their real ``next_obs``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

NO_EXPERT = -1  # the expert column of a transition without the heuristic's move
REPLAY_ARRAYS = ("obs", "action", "reward", "next_obs", "done", "expert")


class Batch(NamedTuple):
    obs: np.ndarray  # (B, obs_dim) float32
    action: np.ndarray  # (B,) int64
    reward: np.ndarray  # (B,) float32
    next_obs: np.ndarray  # (B, obs_dim) float32
    done: np.ndarray  # (B,) bool
    expert: np.ndarray | None = None  # (B,) int64, the heuristic's move in obs; -1 = none


class ReplayBuffer:
    """Fixed-capacity ring buffer; :meth:`sample` draws uniformly (with replacement) from the filled part."""

    def __init__(self, capacity: int, obs_dim: int, seed: int = 0):
        if capacity < 1 or obs_dim < 1:
            raise ValueError(f"capacity and obs_dim must be >= 1, got {capacity}, {obs_dim}")
        self.capacity = int(capacity)
        self.obs_dim = int(obs_dim)
        self.rng = np.random.default_rng(seed)  # the default sampling stream (saved with the buffer)
        self.obs = np.zeros((self.capacity, self.obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((self.capacity, self.obs_dim), dtype=np.float32)
        self.action = np.zeros(self.capacity, dtype=np.int64)
        self.reward = np.zeros(self.capacity, dtype=np.float32)
        self.done = np.zeros(self.capacity, dtype=bool)
        self.expert = np.full(self.capacity, NO_EXPERT, dtype=np.int64)
        self.pos = 0  # next slot to write
        self.size = 0  # filled slots
        self.added = 0  # transitions ever added

    def __len__(self) -> int:
        return self.size

    def add_batch(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray, next_obs: np.ndarray,
                  done: np.ndarray | bool, expert: np.ndarray | None = None) -> None:
        """Append M transitions at once (e.g. all drones of one tick), wrapping around when full.

        Shapes: obs/next_obs ``(M, obs_dim)``, action/reward ``(M,)``, done ``(M,)`` or a scalar, expert
        ``(M,)`` or None (no label: NO_EXPERT).
        If M exceeds the capacity only the last ``capacity`` transitions are kept.
        """
        obs = np.asarray(obs, dtype=np.float32)
        next_obs = np.asarray(next_obs, dtype=np.float32)
        m = obs.shape[0] if obs.ndim == 2 else -1
        if obs.shape != (m, self.obs_dim) or next_obs.shape != (m, self.obs_dim):
            raise ValueError(f"obs and next_obs must have shape (M, {self.obs_dim}); "
                             f"got {obs.shape} and {next_obs.shape}")
        action = np.asarray(action, dtype=np.int64).reshape(-1)
        reward = np.asarray(reward, dtype=np.float32).reshape(-1)
        done = np.broadcast_to(np.asarray(done, dtype=bool), (m,))
        expert = (np.full(max(m, 0), NO_EXPERT, dtype=np.int64) if expert is None
                  else np.asarray(expert, dtype=np.int64).reshape(-1))
        if action.shape != (m,) or reward.shape != (m,) or expert.shape != (m,):
            raise ValueError(f"action, reward and expert must have shape ({m},); "
                             f"got {action.shape}, {reward.shape} and {expert.shape}")
        if m == 0:
            return
        self.added += m
        if m > self.capacity:
            skipped = m - self.capacity
            self.pos = (self.pos + skipped) % self.capacity
            obs, action, reward, next_obs, done, expert = (a[skipped:] for a in (obs, action, reward, next_obs,
                                                                                 done, expert))
            m = self.capacity
        # at most two runs of slots (the second where the ring wraps): slice copies, not an index per row
        first = min(m, self.capacity - self.pos)
        for dst, src in ((slice(self.pos, self.pos + first), slice(0, first)), (slice(0, m - first), slice(first, m))):
            if src.stop > src.start:
                self.obs[dst] = obs[src]
                self.action[dst] = action[src]
                self.reward[dst] = reward[src]
                self.next_obs[dst] = next_obs[src]
                self.done[dst] = done[src]
                self.expert[dst] = expert[src]
        self.pos = (self.pos + m) % self.capacity
        self.size = min(self.size + m, self.capacity)

    def sample(self, batch: int, rng: np.random.Generator | None = None) -> Batch:
        """``batch`` transitions drawn uniformly with replacement from the filled part (copies).

        ``rng`` defaults to the buffer's own generator (seeded at construction, saved in the state dict).
        """
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = (self.rng if rng is None else rng).integers(0, self.size, size=batch)
        return Batch(self.obs[idx], self.action[idx], self.reward[idx], self.next_obs[idx], self.done[idx],
                     self.expert[idx])

    def state_dict(self) -> dict:
        """Everything needed to restore the buffer exactly: filled contents, cursor and RNG state."""
        n = self.size
        return {
            "capacity": self.capacity,
            "obs_dim": self.obs_dim,
            "pos": self.pos,
            "size": self.size,
            "added": self.added,
            "rng": self.rng.bit_generator.state,
            "obs": self.obs[:n].copy(),
            "action": self.action[:n].copy(),
            "reward": self.reward[:n].copy(),
            "next_obs": self.next_obs[:n].copy(),
            "done": self.done[:n].copy(),
            "expert": self.expert[:n].copy(),
        }

    def load_state_dict(self, state: dict) -> None:
        if int(state["capacity"]) != self.capacity or int(state["obs_dim"]) != self.obs_dim:
            raise ValueError(f"replay state is for capacity {state['capacity']}, obs_dim {state['obs_dim']}; "
                             f"this buffer has {self.capacity}, {self.obs_dim}")
        n = int(state["size"])
        state = {"expert": np.full(n, NO_EXPERT, dtype=np.int64), **state}  # checkpoints before the column
        for name in REPLAY_ARRAYS:
            arr = np.asarray(state[name])
            if arr.shape[0] != n:
                raise ValueError(f"replay state {name} has {arr.shape[0]} rows, expected {n}")
            getattr(self, name)[:n] = arr
            getattr(self, name)[n:] = 0
        self.pos = int(state["pos"])
        self.size = n
        self.added = int(state["added"])
        self.rng.bit_generator.state = state["rng"]
