"""Build a policy by its CLI name."""

from __future__ import annotations

from core.config import ALGOS, Config

from .heuristic import HeuristicPolicy
from .levy import LevyPolicy
from .policy import NoDrones, Policy


def make_policy(algo: str, cfg: Config, policy_path: str | None = None) -> Policy:
    """``rl`` and ``hg`` load ``policy_path`` (default: the shipped models/madqn.safetensors for rl, the pure
    MADQN, and models/hg-madqn.safetensors for hg)."""
    if algo == "none":
        return NoDrones()
    if algo == "heuristic":
        return HeuristicPolicy(cfg)
    if algo == "levy":
        return LevyPolicy(cfg)
    if algo in ("rl", "hg"):
        from .learned import DEFAULT_MODEL, DEFAULT_RL_MODEL, hg_policy, load_qnet, rl_policy

        qnet = load_qnet(policy_path, DEFAULT_RL_MODEL if algo == "rl" else DEFAULT_MODEL)
        return rl_policy(cfg, qnet) if algo == "rl" else hg_policy(cfg, qnet)
    raise ValueError(f"unknown algorithm {algo!r}; choose one of {list(ALGOS)}")
