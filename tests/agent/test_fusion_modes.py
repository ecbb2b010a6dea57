"""The fusion modes of issue 43 (core.config.FusionConfig): each flies the heuristic exactly at its limit
(gated: threshold = inf, score: alpha -> inf, coin and episode: lambda = 0), the network alone at the other
end, and does what its name says in between."""

import math

import numpy as np
import pytest
from test_agent_learned import CFG, _episode_observations, _qnet

from agent.heuristic import HeuristicPolicy, heuristic_scores
from agent.learned import FusionPolicy, hg_policy
from core.config import Config, ConfigError
from core.observation import rl_features


def _same_as_heuristic(policy, seed):
    heur = HeuristicPolicy(CFG)
    for obs in _episode_observations(CFG, seed, 40):
        a, b = policy.act(obs, seed), heur.act(obs, seed)
        np.testing.assert_array_equal(a.move, b.move)
        np.testing.assert_array_equal(a.drop, b.drop)


@pytest.mark.parametrize("seed", [0, 7])
@pytest.mark.parametrize("mode, kwargs", [("gated", {"threshold": math.inf}), ("score", {"alpha": math.inf}),
                                          ("score", {"alpha": 1e12}), ("episode", {}), ("coin", {})])
def test_each_mode_at_its_limit_flies_the_heuristic(seed, mode, kwargs):
    lam = 0.0 if mode in ("coin", "episode") else 1.0  # lambda is only read by coin and episode
    _same_as_heuristic(FusionPolicy(CFG, _qnet(), lam, 0.0, mode=mode, **kwargs), seed)


@pytest.mark.parametrize("seed", [0, 7])
def test_score_with_alpha_zero_and_episode_with_lambda_one_fly_the_network(seed):
    qnet = _qnet(3)
    score, episode = (FusionPolicy(CFG, qnet, 1.0, 0.0, mode="score", alpha=0.0),
                      FusionPolicy(CFG, qnet, 1.0, 0.0, mode="episode"))
    for obs in _episode_observations(CFG, seed, 40):
        feats = rl_features(obs, CFG.drones.payload, CFG.pheromone.cap)
        q = qnet.q_values(feats)
        off = ~np.isfinite(heuristic_scores(obs, CFG, seed))
        np.testing.assert_array_equal(score.act(obs, seed).move, np.argmax(np.where(off, -np.inf, q), axis=1))
        np.testing.assert_array_equal(episode.act(obs, seed).move, qnet.greedy(feats))


def test_gated_takes_the_network_move_exactly_where_its_advantage_exceeds_the_threshold():
    qnet = _qnet(3)
    gated = FusionPolicy(CFG, qnet, 1.0, 0.0, mode="gated", threshold=0.3, alpha=math.inf)  # alpha is score's
    took = 0
    for obs in _episode_observations(CFG, 0, 40):
        q = qnet.q_values(rl_features(obs, CFG.drones.payload, CFG.pheromone.cap))
        h = np.argmax(heuristic_scores(obs, CFG, 0), axis=1)
        best = np.argmax(q, axis=1)
        rows = np.arange(len(q))
        expect = np.where(q[rows, best] - q[rows, h] > 0.3, best, h)
        np.testing.assert_array_equal(gated.act(obs, 0).move, expect)
        took += int((expect != h).sum())
    assert took > 0  # the network's move was taken somewhere: the test saw both branches


def test_episode_mode_keeps_each_drones_draw_for_the_whole_episode():
    fusion = FusionPolicy(CFG, _qnet(3), 0.5, 0.0, mode="episode")
    draws = []
    for obs in _episode_observations(CFG, 3, 30):
        fusion.act(obs, 3)
        draws.append(fusion.used_rl.copy())
    draws = np.array(draws)
    assert (draws == draws[0]).all() and 0 < draws[0].sum() < len(draws[0])  # constant in time, mixed in drones


def test_hg_policy_reads_the_scenarios_fusion_and_bad_values_name_the_key():
    cfg = Config().replace(fusion={"mode": "gated", "threshold": 2.5})
    pol = hg_policy(cfg, _qnet())
    assert (pol.mode, pol.threshold) == ("gated", 2.5)
    with pytest.raises(ConfigError, match="fusion.mode"):
        Config().replace(fusion={"mode": "vote"})
    with pytest.raises(ConfigError, match="fusion.alpha"):
        Config().replace(fusion={"alpha": -1.0})


def test_lambda_on_the_command_line_flies_the_coin_under_a_mode_without_lambda():
    from argparse import Namespace

    from core.config import from_args

    assert Config().fusion.mode == "score"  # issue 43's choice, the default
    cfg = from_args(Namespace(lam=0.25))
    assert (cfg.fusion.mode, cfg.train.fusion_lambda) == ("coin", 0.25)
    assert from_args(Namespace(lam=None)).fusion.mode == "score"
