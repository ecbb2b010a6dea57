"""The swarm matters: more drones burn less; any drones burn less than the fire alone."""

from __future__ import annotations

import numpy as np
import pytest

from agent.factory import make_policy
from core.config import Config
from emberswarm.simulate import config_for_algo, run


def _burned(base: Config, algo: str, count: int, episodes: int, seed: int) -> np.ndarray:
    cfg = config_for_algo(base.replace(drones={"count": count}), algo)
    res, _ = run(cfg, algo, make_policy(algo, cfg), episodes, seed)
    assert len(res["episodes"]) == episodes
    return np.array([e["burned_total"] for e in res["episodes"]], dtype=float)


def _check_ordering(base, algo, few, many, episodes, seed):
    none = _burned(base, "none", 0, episodes, seed)
    b_few = _burned(base, algo, few, episodes, seed)
    b_many = _burned(base, algo, many, episodes, seed)
    assert none.mean() > b_few.mean() > b_many.mean(), (none, b_few, b_many)
    assert b_many.mean() < 0.5 * none.mean(), (none, b_many)
    # same seeds, same initial fires: the large swarm beats the fire alone in every episode
    assert np.all(b_many < none), (none, b_many)
    return none, b_few, b_many


@pytest.mark.parametrize("algo", ["heuristic", "levy"])
def test_more_drones_burn_less_small_world(algo):
    base = Config().replace(world={"grid": 100, "ticks": 300, "ignitions": 3, "ignition_min_base_distance": 25})
    _check_ordering(base, algo, 5, 40, episodes=3, seed=7)


@pytest.mark.slow
def test_more_drones_burn_less_paper_like_world():
    # Fig. 8 in miniature: 10 vs 50 drones vs no drones, on a larger grid and more episodes
    base = Config().replace(world={"grid": 150, "ticks": 400, "ignitions": 4, "ignition_min_base_distance": 30})
    _check_ordering(base, "heuristic", 10, 50, episodes=5, seed=1)


@pytest.mark.slow
def test_swarm_size_ordering_on_the_default_scenario():
    # the shipped default (300 x 300, 600 ticks, 6 clusters) on the same six seeds for every swarm size
    base = Config()
    none = _burned(base, "none", 0, 6, 0)
    means = [none.mean()] + [_burned(base, "heuristic", c, 6, 0).mean() for c in (10, 30, 50)]
    assert all(a > b for a, b in zip(means, means[1:], strict=False)), means
    assert means[-1] < 0.75 * means[0], means
