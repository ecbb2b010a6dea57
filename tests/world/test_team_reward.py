"""reward.kind = "team": each drone is charged the cells that newly ignite (global share or within R)."""

from __future__ import annotations

import numpy as np
import pytest

from agent.heuristic import HeuristicPolicy
from core.config import load
from world.engine import Engine
from world.fire import BURNING


def _charges(scope: str, ticks: int = 80, radius: int = 6):
    cfg = load(None, {"world": {"grid": 40, "ticks": ticks}, "drones": {"count": 10, "base_x": 4, "base_y": 4},
                      "reward": {"kind": "team", "team_scope": scope, "team_radius": radius, "shaping": 0.0,
                                 "r_ignite": 1.0}})
    seed, policy = 5, HeuristicPolicy(cfg)
    engine = Engine(cfg, seed)
    for _ in range(ticks):
        before = engine.state.cells.copy()
        tick = engine.tick(lambda o: policy.act(o, seed))
        s = engine.state
        new = np.flatnonzero((before.reshape(-1) != BURNING) & (s.cells.reshape(-1) == BURNING))
        yield cfg, s, new, tick.events.ignited, -s.reward.astype(np.float64)


def test_global_team_charges_add_up_to_the_worlds_new_ignitions():
    total = 0
    for _, s, new, ignited, charged in _charges("global"):
        assert new.size == ignited
        assert charged.sum() == pytest.approx(ignited, rel=1e-5, abs=1e-5)
        if ignited:
            assert np.allclose(charged[s.alive], ignited / s.alive.sum(), rtol=1e-5)
        total += ignited
    assert total > 0  # the fire spread: the test saw charges


def test_local_team_charges_count_the_new_ignitions_within_r():
    charged_somewhere = False
    for cfg, s, new, _, charged in _charges("local"):
        iy, ix = np.divmod(new, cfg.world.grid)
        r = cfg.reward.team_radius
        want = [int(((abs(ix - x) <= r) & (abs(iy - y) <= r)).sum()) for x, y in zip(s.x, s.y, strict=True)]
        assert np.array_equal(charged, np.array(want, dtype=np.float64) * s.alive)
        charged_somewhere |= bool(charged.any())
    assert charged_somewhere


def test_team_with_shaping_adds_the_papers_terms():
    cfg = load(None, {"world": {"grid": 40, "ticks": 30}, "drones": {"count": 6, "base_x": 4, "base_y": 4}})
    team = cfg.replace(reward={"kind": "team", "team_scope": "global", "shaping": 2.0, "r_ignite": 0.5})
    seed, policy = 9, HeuristicPolicy(cfg)
    a, b = Engine(cfg, seed), Engine(team, seed)
    for _ in range(30):
        before = b.state.cells.copy()
        a.tick(lambda o: policy.act(o, seed))
        tb = b.tick(lambda o: policy.act(o, seed))
        assert np.array_equal(a.state.cells, b.state.cells)  # the reward changes nothing in the world
        new = int(((before != BURNING) & (b.state.cells == BURNING)).sum())
        assert tb.events.ignited == new
        share = 0.5 * new / b.state.alive.sum()
        assert np.allclose(b.state.reward, (2.0 * a.state.reward - share) * b.state.alive, atol=1e-5)
