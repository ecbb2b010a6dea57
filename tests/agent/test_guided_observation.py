"""observation.kind = "guided" carries the heuristic's guidance: the scores it acts on, its pick, N_new."""

from __future__ import annotations

import numpy as np

from agent.heuristic import HeuristicPolicy, heuristic_scores
from agent.learned import FusionPolicy, network_features
from agent.qnetwork import NumpyQNetwork
from core.config import load
from core.observation import GUIDED_PICK, GUIDED_SCORES, OBS_DIMS, OFF_GRID_GAP, PAPER_DIM, features, rl_features
from world.engine import Engine

CFG = load(None, {"world": {"grid": 40, "ticks": 60}, "drones": {"count": 12, "base_x": 4, "base_y": 4},
                  "observation": {"kind": "guided"}})


def _episode_observations(seed: int = 11):
    engine, policy = Engine(CFG, seed), HeuristicPolicy(CFG)
    for _ in range(CFG.world.ticks):
        obs = engine.observe()
        yield obs
        engine.tick(lambda o: policy.act(o, seed), obs=obs)


def test_guided_features_are_the_heuristics_scores_pick_and_n_new():
    seed, off_seen, heuristic = 11, 0, HeuristicPolicy(CFG)
    for obs in _episode_observations(seed):
        x = network_features(obs, "guided", CFG, seed)
        want = heuristic_scores(obs, CFG, seed)  # what agent/heuristic.py argmaxes, tie-break included
        assert x.shape == (len(obs), OBS_DIMS["guided"]) == (len(obs), PAPER_DIM + 24)
        assert np.array_equal(x[:, :PAPER_DIM], rl_features(obs, CFG.drones.payload, CFG.pheromone.cap))
        on = np.isfinite(want)
        assert np.array_equal(x[:, GUIDED_SCORES][on], want[on].astype(np.float32))
        off_seen += int((~on).sum())
        for row in np.flatnonzero((~on).any(axis=1)):  # a move off the grid ranks last, OFF_GRID_GAP below
            low = want[row][on[row]].min()
            assert np.allclose(x[row, GUIDED_SCORES][~on[row]], low - OFF_GRID_GAP)
        pick = np.argmax(x[:, GUIDED_PICK], axis=1)
        assert np.array_equal(x[:, GUIDED_PICK].sum(axis=1), np.ones(len(obs)))
        assert np.array_equal(pick, heuristic.act(obs, seed).move)
        window = (2 * CFG.heuristic.count_radius + 1) ** 2
        assert np.allclose(x[:, PAPER_DIM + 16:], obs.n_new / window)
    assert off_seen > 0  # drones start at the base in a corner: some moves leave the grid


def test_guided_needs_the_scores_and_a_fusion_policy_uses_them():
    obs = next(_episode_observations())
    try:
        features(obs, "guided", CFG.drones.payload, CFG.pheromone.cap, CFG.heuristic.count_radius)
    except ValueError as e:
        assert "guided" in str(e)
    else:
        raise AssertionError("guided features without scores must fail")
    rng = np.random.default_rng(0)
    net = NumpyQNetwork([rng.standard_normal((8, OBS_DIMS["guided"])).astype(np.float32)], [np.zeros(8, np.float32)])
    policy = FusionPolicy(CFG, net, 1.0, 0.0)
    assert policy.observation_kind == "guided"
    assert np.array_equal(policy.act(obs, 11).move, net.greedy(network_features(obs, "guided", CFG, 11)))


def test_a_fusion_policy_acts_as_its_two_halves_row_by_row():
    """lambda = 0.5 on a guided network: the heuristic's rows (and every row's heuristic_move) are the
    heuristic's moves, the RL rows the network's epsilon-greedy moves on their own features, although the
    policy scores each row once for both."""
    from agent.policy import STREAM_FUSION
    from core.counter_rng import drone_uniforms

    rng = np.random.default_rng(1)
    net = NumpyQNetwork([rng.standard_normal((8, OBS_DIMS["guided"])).astype(np.float32)], [np.zeros(8, np.float32)])
    policy = FusionPolicy(CFG, net, 0.5, 0.2, keep_heuristic_move=True)
    heuristic, seed, mixed = HeuristicPolicy(CFG), 11, 0
    for obs in _episode_observations(seed):
        move = policy.act(obs, seed).move
        want = heuristic.act(obs, seed).move
        np.testing.assert_array_equal(policy.heuristic_move, want)
        u = drone_uniforms(seed, obs.drone_id, obs.tick, 3, STREAM_FUSION)
        rl = u[:, 0] < 0.5
        np.testing.assert_array_equal(move[~rl], want[~rl])
        if rl.any():
            feats = network_features(obs.rows(rl), "guided", CFG, seed)
            np.testing.assert_array_equal(move[rl], net.act(feats, u[rl, 1], u[rl, 2], 0.2))
        mixed += int(0 < rl.sum() < len(obs))
    assert mixed > 10


def test_acting_on_the_observations_just_featurised_scores_them_once(monkeypatch):
    import agent.learned as learned

    calls = []
    real = learned.heuristic_scores
    monkeypatch.setattr(learned, "heuristic_scores", lambda o, c, s: calls.append(len(o)) or real(o, c, s))
    rng = np.random.default_rng(2)
    net = NumpyQNetwork([rng.standard_normal((8, OBS_DIMS["guided"])).astype(np.float32)], [np.zeros(8, np.float32)])
    policy, obs = FusionPolicy(CFG, net, 0.5, 0.0), next(_episode_observations())
    fresh = FusionPolicy(CFG, net, 0.5, 0.0).act(obs, 11).move
    calls.clear()
    policy.features(obs, 11)
    np.testing.assert_array_equal(policy.act(obs, 11).move, fresh)
    assert calls == [len(obs)]  # the features' scores served the act
    policy.act(obs.rows(slice(None)), 11)  # other observations (an equal copy): scored again
    policy.features(obs, 11)
    policy.act(obs, 12)  # another episode's seed: scored again
    assert calls == [len(obs)] * 4
    policy.features(obs, 11)
    obs.rho_cov = obs.rho_cov.copy()  # what a link reading the drones' own maps does to observations
    policy.act(obs, 11)
    assert calls == [len(obs)] * 6
