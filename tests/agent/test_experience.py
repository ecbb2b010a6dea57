"""agent.experience: one transition rule for train and the drone process, whatever groups the drones come in."""

from __future__ import annotations

import numpy as np
import pytest

from agent.experience import TransitionBuilder
from agent.heuristic import HeuristicPolicy
from core.actions import MODE_RETURN
from core.config import load
from core.observation import features
from world.engine import Engine

CFG = load(None, {"world": {"grid": 40, "ticks": 60, "ignition_min_base_distance": 10},
                  "drones": {"count": 6, "payload": 1}})  # one ball each: drones fly back to base to reload


def _episode(seed: int = 3):
    """Each tick's observations, features and chosen moves of a small heuristic episode, and the world's
    reward after each tick."""
    engine, policy = Engine(CFG, seed), HeuristicPolicy(CFG)
    obs = engine.observe()
    ticks = []
    for _ in range(CFG.world.ticks):
        tick = engine.tick(lambda o: policy.act(o, seed), obs=obs)
        ticks.append((obs, _feats(obs), tick.actions.move.copy(), engine.state.reward.copy()))
        obs = engine.observe()
    return ticks, (obs, _feats(obs))


def _feats(obs):
    return features(obs, "paper", CFG.drones.payload, CFG.pheromone.cap, CFG.heuristic.count_radius)


def test_whole_world_transitions_follow_the_rule_the_trainer_always_used():
    """(s_t, a_t, reward after tick t, s_t+1) for every drone not returning to base at t, in drone order."""
    ticks, last = _episode()
    builder = TransitionBuilder()
    nexts = [(o, f) for o, f, _, _ in ticks[1:]] + [last]
    returning = 0
    for (obs, feats, move, reward), (next_obs, next_feats) in zip(ticks, nexts, strict=True):
        builder.open(obs, feats, move)
        t = builder.close(next_obs, next_feats)
        acting = obs.mode != MODE_RETURN
        returning += int((~acting).sum())
        np.testing.assert_array_equal(t.drone_id, obs.drone_id[acting])
        np.testing.assert_array_equal(t.obs, feats[acting])
        np.testing.assert_array_equal(t.action, move[acting])
        np.testing.assert_array_equal(t.reward, reward[acting])
        np.testing.assert_array_equal(t.next_obs, next_feats[acting])
        assert t.expert is None
    assert returning > 0, "no drone returned to base: the rule's other half is untested"


def test_groups_in_any_split_give_the_same_transitions_as_the_whole_world():
    """A drone process sees its drones in groups (and a late part of a group after the rest)."""
    ticks, last = _episode()
    rng = np.random.default_rng(0)
    whole, split = TransitionBuilder(), TransitionBuilder()
    want: list[tuple] = []
    got: list[tuple] = []
    stream = ticks + [(last[0], last[1], None, None)]
    for obs, feats, move, _ in stream:
        for builder, out, parts in ((whole, want, [np.arange(len(obs))]),
                                    (split, got, np.array_split(rng.permutation(len(obs)), rng.integers(1, 4)))):
            for rows in parts:
                part = obs.rows(rows)
                t = builder.close(part, feats[rows])
                out += [(int(i), a, r, s.tobytes(), n.tobytes())
                        for i, a, r, s, n in zip(t.drone_id, t.action, t.reward, t.obs, t.next_obs, strict=True)]
                if move is not None:
                    builder.open(part, feats[rows], move[rows])
    assert len(want) > 0
    assert sorted(got) == sorted(want)


def test_a_drone_missing_at_the_next_tick_leaves_no_transition_and_labels_travel_with_moves():
    ticks, _ = _episode()
    (obs0, f0, m0, _), (obs1, f1, m1, _), (obs2, f2, _, _) = ticks[0], ticks[1], ticks[2]
    builder = TransitionBuilder()
    builder.open(obs0, f0, m0, expert=(m0 + 1) % 8)
    kept = np.arange(1, len(obs1))  # the drone of row 0 is not observed at tick 1 (its process was lost)
    t = builder.close(obs1.rows(kept), f1[kept])
    np.testing.assert_array_equal(t.drone_id, obs1.drone_id[kept])
    np.testing.assert_array_equal(t.expert, (m0[kept] + 1) % 8)
    assert len(builder.close(obs1.rows(kept), f1[kept])) == 0, "a move is closed once"
    builder.open(obs1.rows(kept), f1[kept], m1[kept])
    # back at tick 2: its move of tick 0 is not the one before, so it completes nothing
    t = builder.close(obs2, f2)
    assert obs2.drone_id[0] not in t.drone_id
    assert len(t) == int((obs1.mode[kept] != MODE_RETURN).sum())


def test_features_of_another_width_need_a_clear_first():
    ticks, _ = _episode()
    obs, feats, move, _ = ticks[0]
    builder = TransitionBuilder()
    builder.open(obs, feats, move)
    with pytest.raises(ValueError, match="clear"):
        builder.close(ticks[1][0], np.zeros((len(obs), feats.shape[1] + 3), dtype=np.float32))
    builder.clear()
    assert len(builder.close(ticks[1][0], np.zeros((len(obs), feats.shape[1] + 3), dtype=np.float32))) == 0
