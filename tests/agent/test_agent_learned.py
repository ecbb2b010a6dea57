"""HG-MADQN fusion: lambda = 0 is the heuristic, lambda = 1 is pure RL, action for action."""

import numpy as np
import pytest

from agent.heuristic import HeuristicPolicy
from agent.learned import FusionPolicy
from agent.qnetwork import NumpyQNetwork
from core.config import Config
from core.observation import rl_features
from world.sensing import observe
from world.state import init_state
from world.step import step


def _qnet(seed=0):
    rng = np.random.default_rng(seed)
    sizes = [54, 32, 16, 8]
    arrays = {}
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        arrays[f"layers.{2 * i}.weight"] = rng.standard_normal((b, a)).astype(np.float32) * 0.3
        arrays[f"layers.{2 * i}.bias"] = rng.standard_normal(b).astype(np.float32) * 0.1
    return NumpyQNetwork.from_arrays(arrays)


def _episode_observations(cfg, seed, ticks):
    """Observations along a heuristic episode (a realistic spread of states)."""
    state, out, pol = init_state(cfg, seed), [], HeuristicPolicy(cfg)
    for _ in range(ticks):
        obs = observe(state)
        out.append(obs)
        state, _ = step(state, pol.act(obs, seed), seed, inplace=True)
    return out


CFG = Config().replace(world={"grid": 80, "ticks": 60}, drones={"count": 12})


@pytest.mark.parametrize("seed", [0, 7])
def test_lambda_zero_is_the_heuristic(seed):
    fusion, heur = FusionPolicy(CFG, _qnet(), 0.0, 0.05), HeuristicPolicy(CFG)
    for obs in _episode_observations(CFG, seed, 40):
        a, b = fusion.act(obs, seed), heur.act(obs, seed)
        np.testing.assert_array_equal(a.move, b.move)
        np.testing.assert_array_equal(a.drop, b.drop)


@pytest.mark.parametrize("seed", [0, 7])
def test_lambda_one_is_pure_rl_epsilon_greedy(seed):
    qnet = _qnet(3)
    greedy = FusionPolicy(CFG, qnet, 1.0, 0.0)
    for obs in _episode_observations(CFG, seed, 40):
        feats = rl_features(obs, CFG.drones.payload, CFG.pheromone.cap)
        np.testing.assert_array_equal(greedy.act(obs, seed).move, qnet.greedy(feats))


def test_mixed_lambda_uses_rl_at_the_rate_lambda():
    fusion = FusionPolicy(CFG, _qnet(), 0.5, 0.05)
    used = [fusion.act(obs, 3) is not None and fusion.used_rl.mean() for obs in _episode_observations(CFG, 3, 60)]
    # 60 ticks x 12 drones Bernoulli(0.5) draws: mean within 4 sigma of 0.5.
    assert abs(np.mean(used) - 0.5) < 4 * np.sqrt(0.25 / (60 * 12))


def test_lambda_out_of_range_is_rejected():
    with pytest.raises(ValueError, match="lambda"):
        FusionPolicy(CFG, _qnet(), 1.5, 0.05)
