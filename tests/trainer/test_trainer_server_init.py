"""The online trainer starts from a network of another input kind than the scenario's, trains it on its own
input, and counts (instead of dying on) transitions of another width."""

import numpy as np

from core.config import Config, TrainConfig
from core.observation import OBS_DIMS
from nodes.trainer import TrainerNode
from protocol import payloads
from trainer.dqn import DQN


def _guided_network(tmp_path, hidden):
    dqn = DQN(TrainConfig(hidden=hidden), seed=1, obs_dim=OBS_DIMS["guided"])
    return dqn.save_policy(tmp_path / "guided.safetensors")


def _batch(obs_dim: int, n: int = 4) -> bytes:
    rng = np.random.default_rng(obs_dim)
    obs = rng.random((n, obs_dim), dtype=np.float32)
    return payloads.encode_transitions(payloads.Transitions(
        1, 1, obs, np.zeros(n, dtype=np.int64), np.ones(n, dtype=np.float32), obs, np.zeros(n, dtype=bool)))


def test_a_guided_network_is_trained_on_guided_features_under_a_paper_scenario(tmp_path):
    cfg = Config()
    cfg.train.hidden = [16, 8]
    assert cfg.observation.kind == "paper"
    init = _guided_network(tmp_path, [16, 8])
    logs: list[str] = []
    server = TrainerNode(tmp_path / "t", cfg=cfg, init_policy=str(init), log=logs.append)
    dqn = server._dqn(cfg)
    assert dqn.obs_dim == OBS_DIMS["guided"] != OBS_DIMS["paper"]
    assert any("'guided' features" in m for m in logs), logs
    # the guided network's weights, not fresh ones
    from agent.qnetwork import NumpyQNetwork

    x = np.random.default_rng(0).random((3, dqn.obs_dim), dtype=np.float32)
    want = NumpyQNetwork.load(init).q_values(x)
    import torch

    with torch.no_grad():
        got = dqn.online(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    # a batch of the network's width is learned from; one of the scenario's width is counted, not fatal
    assert server._drain(dqn, (None, _batch(OBS_DIMS["guided"])), budget=0.0) == 4
    assert server._drain(dqn, (None, _batch(OBS_DIMS["paper"])), budget=0.0) == 0
    assert server.rejected == {"obs_dim": 1} and len(dqn.replay) == 4


def test_another_hidden_size_starts_fresh_on_the_scenarios_input(tmp_path):
    cfg = Config()
    cfg.train.hidden = [16, 8]
    logs: list[str] = []
    server = TrainerNode(tmp_path / "t", cfg=cfg, init_policy=str(_guided_network(tmp_path, [32])),
                           log=logs.append)
    assert server._dqn(cfg).obs_dim == OBS_DIMS["paper"]
    assert any("starting from fresh weights" in m for m in logs), logs
