"""Build a policy by its CLI name."""

from __future__ import annotations

from emberswarm.config import Config

from .heuristic import HeuristicPolicy
from .levy import LevyPolicy
from .policy import NoDrones, Policy

ALGOS = ("none", "heuristic", "levy")


def make_policy(algo: str, cfg: Config, policy_path: str | None = None) -> Policy:
    if algo == "none":
        return NoDrones()
    if algo == "heuristic":
        return HeuristicPolicy(cfg)
    if algo == "levy":
        return LevyPolicy(cfg)
    raise ValueError(f"unknown algorithm {algo!r}; choose one of {list(ALGOS)}")
