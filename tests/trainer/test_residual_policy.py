"""policy.residual: Q = residual_scale x (heuristic score - best score) + an MLP whose last layer starts at 0
(residual_in = q), or the prior added only where a move is chosen (residual_in = choice)."""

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
from trainer.replay import Batch
from world.engine import Engine

GUIDED = OBS_DIMS["guided"]


def _tiny_cfg(**policy) -> Config:
    return Config().replace(world={"grid": 40, "ticks": 60}, drones={"count": 12, "base_x": 4, "base_y": 4},
                            observation={"kind": "guided"}, policy={"residual": True, **policy},
                            train={"hidden": [16, 8], "precision": "fp32"})  # exact-arithmetic checks below


def test_residual_needs_the_guided_input():
    with pytest.raises(ConfigError, match="policy.residual"):
        Config().replace(policy={"residual": True})
    with pytest.raises(ValueError, match="guided"):
        QNetwork(OBS_DIMS["paper"], 8, [8], residual_scale=1.0)


@pytest.mark.parametrize("where", ["q", "choice"])
def test_untrained_residual_network_flies_the_heuristic(where):
    """The zeroed last layer leaves only the prior, whose argmax is the heuristic's move (tie-break included)."""
    cfg = _tiny_cfg(residual_in=where)
    net = QNetwork(GUIDED, 8, cfg.train.hidden, cfg.policy.prior_scale(), where)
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


@pytest.mark.parametrize("where", ["q", "choice"])
def test_numpy_and_torch_give_the_same_q_and_the_wire_keeps_the_prior(tmp_path, where):
    cfg = _tiny_cfg(residual_scale=2.5, residual_in=where)
    torch.manual_seed(0)
    net = QNetwork(GUIDED, 8, cfg.train.hidden, cfg.policy.prior_scale(), where)
    torch.nn.init.normal_(net.layers[-1].weight)  # a trained-looking correction
    x = np.random.default_rng(1).standard_normal((64, GUIDED)).astype(np.float32)
    prior = residual_prior(x, np.float32(2.5))
    with torch.no_grad():
        q_torch = net(torch.from_numpy(x))
        choice = net.choice(torch.from_numpy(x), q_torch).numpy()
        mlp = net.layers(torch.from_numpy(x)).numpy()
    q_torch = q_torch.numpy()
    assert np.abs(mlp).max() > 0.1  # the correction is not zero, so the comparisons below see both parts
    np.testing.assert_allclose(q_torch, mlp + prior if where == "q" else mlp, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(choice, mlp + prior, rtol=1e-5, atol=1e-5)  # moves are chosen with the prior
    path = save_policy(net, tmp_path / "policy.safetensors")
    from_file = NumpyQNetwork.load(path)
    _, tensors = payloads.decode_policy(payloads.encode_policy(1, from_file.arrays()))
    for qnet in (from_file, NumpyQNetwork.from_arrays(tensors)):
        assert (qnet.residual_scale, qnet.residual_in) == (np.float32(2.5), where)
        np.testing.assert_allclose(qnet.q_values(x), q_torch, rtol=1e-5, atol=1e-5)
        assert (qnet.greedy(x) == np.argmax(choice, axis=1)).mean() >= 0.95  # float ties aside


@pytest.mark.parametrize("double_dqn", [False, True])
def test_with_the_prior_outside_q_the_td_target_takes_the_anchored_next_move(double_dqn):
    """residual_in = choice: y = r + gamma Q_target(s', a'), a' = argmax [Q_target(s', .) + prior(s', .)], not the
    max of Q_target alone (which would fit the values of the unanchored greedy policy)."""
    cfg = _tiny_cfg(residual_scale=3.0, residual_in="choice")
    cfg = cfg.replace(train={"double_dqn": double_dqn})
    dqn = DQN(cfg.train, seed=2, obs_dim=GUIDED, policy=cfg.policy)  # online = target after the sync below
    torch.nn.init.normal_(dqn.online.layers[-1].weight)
    dqn.sync_target()
    rng = np.random.default_rng(5)
    obs, nxt = (rng.standard_normal((32, GUIDED)).astype(np.float32) for _ in range(2))
    batch = Batch(obs, rng.integers(0, 8, 32), rng.standard_normal(32).astype(np.float32), nxt, np.zeros(32, bool))
    with torch.no_grad():
        q_next = dqn.target(torch.from_numpy(nxt)).numpy()
        q = dqn.online(torch.from_numpy(obs)).numpy()[np.arange(32), batch.action]
    pick = np.argmax(q_next + residual_prior(nxt, np.float32(3.0)), axis=1)
    assert (pick != np.argmax(q_next, axis=1)).any()  # the prior changes some a'
    y = batch.reward + cfg.train.gamma * q_next[np.arange(32), pick]
    want = np.mean((q - y) ** 2) if cfg.train.loss == "mse" else torch.nn.functional.smooth_l1_loss(
        torch.from_numpy(q), torch.from_numpy(y)).item()
    assert dqn.td_loss(batch).item() == pytest.approx(float(want), rel=1e-5)


def test_residual_survives_a_checkpoint(tmp_path):
    cfg = _tiny_cfg(residual_in="choice")
    dqn = DQN(cfg.train, seed=4, obs_dim=GUIDED, policy=cfg.policy)
    again = DQN.resume(dqn.checkpoint(tmp_path / "trainer.pt"), cfg.train)
    assert (again.residual_scale, again.residual_in) == (1.0, "choice")
    assert again.numpy_policy().residual_in == "choice"
    plain = DQN(TrainConfig(hidden=[8]), seed=4)
    assert plain.residual_scale == 0.0 and "residual_scale" not in plain.online.state_dict()
