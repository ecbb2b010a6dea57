"""The reward split into its terms (world.reward.reward_terms) adds up to the reward the world pays."""

from __future__ import annotations

import numpy as np
import pytest

from agent.heuristic import HeuristicPolicy
from core.config import load
from world.engine import Engine
from world.reward import TERMS, reward_terms

KINDS = {
    "paper": {"kind": "paper"},
    "extinguished": {"kind": "extinguished", "r_fire": 1.0},
    "team": {"kind": "team", "team_scope": "local", "team_radius": 5, "shaping": 0.5, "r_ignite": 0.3},
}


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_terms_add_up_to_the_reward_of_every_tick(kind):
    cfg = load(None, {"world": {"grid": 40, "ticks": 60}, "drones": {"count": 10, "base_x": 4, "base_y": 4},
                      "reward": KINDS[kind]})
    seed, policy = 3, HeuristicPolicy(cfg)
    engine = Engine(cfg, seed)
    nonzero = dict.fromkeys(TERMS, False)
    for _ in range(cfg.world.ticks):
        events = engine.tick(lambda o: policy.act(o, seed)).events
        terms = reward_terms(cfg.reward, events.reward_inputs)
        total = sum(t.astype(np.float64) for t in terms.values()) * engine.state.alive
        assert np.allclose(total, engine.state.reward, atol=1e-5)
        for name, t in terms.items():
            nonzero[name] |= bool(np.any(t != 0))
    assert nonzero["new"] and nonzero["overlap"]  # the terms are really split, not all in one
    assert nonzero["ignite"] == (kind == "team")  # the team charge exists only in the team reward
