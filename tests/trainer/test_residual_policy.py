"""policy.residual: Q = residual_scale x (heuristic score - best score) + an MLP whose last layer starts at 0."""

import numpy as np
import pytest
import torch

from agent.heuristic import HeuristicPolicy
from agent.learned import FusionPolicy
from agent.qnetwork import NumpyQNetwork
from core.config import Config, ConfigError, TrainConfig
from core.observation import OBS_DIMS, residual_prior
from protocol import payloads
from trainer.dqn import DQN
from trainer.qnet import QNetwork, policy_arrays, save_policy
from world.engine import Engine

GUIDED = OBS_DIMS["guided"]


def _tiny_cfg(**policy) -> Config:
    return Config().replace(world={"grid": 40, "ticks": 60}, drones={"count": 12, "base_x": 4, "base_y": 4},
                            observation={"kind": "guided"}, policy={"residual": True, **policy},
                            train={"hidden": [16, 8]})


def test_residual_needs_the_guided_input():
    with pytest.raises(ConfigError, match="policy.residual"):
        Config().replace(policy={"residual": True})
    with pytest.raises(ValueError, match="guided"):
        QNetwork(OBS_DIMS["paper"], 8, [8], residual_scale=1.0)


def test_untrained_residual_network_flies_the_heuristic():
    """The zeroed last layer leaves only the prior, whose argmax is the heuristic's move (tie-break included)."""
    cfg = _tiny_cfg()
    net = QNetwork(GUIDED, 8, cfg.train.hidden, cfg.policy.prior_scale())
    qnet = NumpyQNetwork.from_arrays(policy_arrays(net))
    fused, heuristic = FusionPolicy(cfg, qnet, 1.0, 0.0), HeuristicPolicy(cfg)
    engine = Engine(cfg, seed=3)
    moves = 0
    for _ in range(cfg.world.ticks):
        obs = engine.observe()
        a = fused.act(obs, 3)
        np.testing.assert_array_equal(a.move, heuristic.act(obs, 3).move)
        moves += len(a.move)
        engine.tick(lambda _, a=a: a, obs=obs)
    assert moves == cfg.world.ticks * cfg.drones.count


def test_numpy_and_torch_give_the_same_q_and_the_wire_keeps_the_prior(tmp_path):
    cfg = _tiny_cfg(residual_scale=2.5)
    torch.manual_seed(0)
    net = QNetwork(GUIDED, 8, cfg.train.hidden, cfg.policy.prior_scale())
    torch.nn.init.normal_(net.layers[-1].weight)  # a trained-looking correction
    x = np.random.default_rng(1).standard_normal((64, GUIDED)).astype(np.float32)
    with torch.no_grad():
        q_torch = net(torch.from_numpy(x)).numpy()
    mlp = q_torch - residual_prior(x, np.float32(2.5))
    assert np.abs(mlp).max() > 0.1  # the correction is not zero, so the comparison below sees both parts
    path = save_policy(net, tmp_path / "policy.safetensors")
    from_file = NumpyQNetwork.load(path)
    _, tensors = payloads.decode_policy(payloads.encode_policy(1, from_file.arrays()))
    for qnet in (from_file, NumpyQNetwork.from_arrays(tensors)):
        assert qnet.residual_scale == np.float32(2.5)
        np.testing.assert_allclose(qnet.q_values(x), q_torch, rtol=1e-5, atol=1e-5)


def test_residual_survives_a_checkpoint(tmp_path):
    cfg = _tiny_cfg()
    dqn = DQN(cfg.train, seed=4, obs_dim=GUIDED, residual_scale=cfg.policy.prior_scale())
    again = DQN.resume(dqn.checkpoint(tmp_path / "trainer.pt"), cfg.train)
    assert again.residual_scale == 1.0 and again.numpy_policy().residual_scale == np.float32(1.0)
    plain = DQN(TrainConfig(hidden=[8]), seed=4)
    assert plain.residual_scale == 0.0 and "residual_scale" not in plain.online.state_dict()
