"""The torch Q-network, its policy file, and the numpy runtime that drones execute."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.numpy import load_file

from agent.qnetwork import NumpyQNetwork
from trainer.qnet import N_ACTIONS, OBS_DIM, QNetwork, policy_arrays, save_policy


def _net(hidden, seed=0):
    torch.manual_seed(seed)
    return QNetwork(OBS_DIM, N_ACTIONS, hidden)


def test_dimensions_match_the_world():
    assert OBS_DIM == 54
    assert N_ACTIONS == 8


def test_state_dict_keys_are_stable():
    net = _net([32, 16])
    assert list(net.state_dict()) == ["layers.0.weight", "layers.0.bias", "layers.2.weight", "layers.2.bias",
                                      "layers.4.weight", "layers.4.bias"]
    assert net.state_dict()["layers.0.weight"].shape == (32, 54)
    assert net.state_dict()["layers.4.weight"].shape == (8, 16)


@pytest.mark.parametrize("hidden", [[32, 16], [1024, 512], [7]])
def test_numpy_matches_torch_through_policy_file(tmp_path, hidden):
    net = _net(hidden, seed=3)
    path = save_policy(net, tmp_path / "policy.safetensors", {"note": "test"})
    policy = NumpyQNetwork.load(path)
    rng = np.random.default_rng(1)
    obs = np.concatenate([rng.random((200, OBS_DIM), dtype=np.float32),
                          rng.standard_normal((56, OBS_DIM)).astype(np.float32) * 3])
    with torch.no_grad():
        expected = net(torch.from_numpy(obs)).numpy()
    got = policy.q_values(obs)
    assert got.dtype == np.float32 and got.shape == (256, N_ACTIONS)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-5)
    np.testing.assert_allclose(policy.q_values(obs[5]), expected[5], rtol=0, atol=1e-5)


def test_policy_file_holds_float32_weights_and_string_metadata(tmp_path):
    net = _net([32, 16])
    path = save_policy(net, tmp_path / "sub" / "policy.safetensors",
                       {"episode": 7, "version": "999", "scenario": "default"})
    tensors = load_file(str(path))
    assert set(tensors) == set(net.state_dict())
    assert all(t.dtype == np.float32 for t in tensors.values())
    with safe_open(str(path), framework="numpy") as f:
        meta = f.metadata()
    assert meta["obs_dim"] == "54" and meta["n_actions"] == "8"
    assert json.loads(meta["hidden"]) == [32, 16]
    assert meta["version"] == "1"  # architecture keys win over the caller's
    assert meta["episode"] == "7" and meta["scenario"] == "default"
    assert not (tmp_path / "sub" / "policy.safetensors.tmp").exists()
    policy = NumpyQNetwork.load(path)
    assert policy.hidden == [32, 16] and policy.metadata["scenario"] == "default"


def test_from_arrays_matches_load_and_round_trips(tmp_path):
    net = _net([32, 16])
    arrays = policy_arrays(net)
    a = NumpyQNetwork.from_arrays(arrays)
    b = NumpyQNetwork.load(save_policy(net, tmp_path / "policy.safetensors"))
    obs = np.random.default_rng(0).random((10, OBS_DIM), dtype=np.float32)
    np.testing.assert_array_equal(a.q_values(obs), b.q_values(obs))
    c = NumpyQNetwork.from_arrays(a.arrays())
    np.testing.assert_array_equal(a.q_values(obs), c.q_values(obs))


def test_from_arrays_rejects_malformed_weights():
    arrays = policy_arrays(_net([32, 16]))
    bad = dict(arrays)
    bad["layers.2.weight"] = bad["layers.2.weight"][:, :-1]
    with pytest.raises(ValueError, match="inputs"):
        NumpyQNetwork.from_arrays(bad)
    missing = {k: v for k, v in arrays.items() if k != "layers.4.bias"}
    with pytest.raises(ValueError, match="bias"):
        NumpyQNetwork.from_arrays(missing)
    with pytest.raises(ValueError, match="unexpected"):
        NumpyQNetwork.from_arrays({**arrays, "head.weight": arrays["layers.0.weight"]})
    nan = dict(arrays)
    nan["layers.0.bias"] = np.full_like(arrays["layers.0.bias"], np.nan)
    with pytest.raises(ValueError, match="finite"):
        NumpyQNetwork.from_arrays(nan)
    with pytest.raises(ValueError, match="metadata"):
        NumpyQNetwork.from_arrays(arrays, {"hidden": "[32, 17]"})
    with pytest.raises(ValueError, match="shape"):
        NumpyQNetwork.from_arrays(arrays).q_values(np.zeros((3, 53), np.float32))


def test_flop_per_row_counts_a_multiply_and_an_add_per_weight():
    policy = NumpyQNetwork.from_arrays(policy_arrays(_net([32, 16], seed=5)))
    assert policy.flop_per_row == 2 * (OBS_DIM * 32 + 32 * 16 + 16 * 8)


def test_act_greedy_explore_and_mixed():
    net = _net([32, 16], seed=5)
    policy = NumpyQNetwork.from_arrays(policy_arrays(net))
    rng = np.random.default_rng(2)
    obs = rng.random((64, OBS_DIM), dtype=np.float32)
    with torch.no_grad():
        greedy = net(torch.from_numpy(obs)).argmax(dim=1).numpy()
    u_explore, u_action = rng.random(64), rng.random(64)

    a0 = policy.act(obs, u_explore, u_action, 0.0)
    assert a0.dtype == np.int64 and a0.shape == (64,)
    np.testing.assert_array_equal(a0, greedy)

    a1 = policy.act(obs, u_explore, u_action, 1.0)
    np.testing.assert_array_equal(a1, np.floor(u_action * 8).astype(np.int64))

    eps = 0.3
    ran = policy.rows_evaluated
    mixed = policy.act(obs, u_explore, u_action, eps)
    explore = u_explore < eps
    assert 0 < explore.sum() < 64
    assert policy.rows_evaluated - ran == (~explore).sum()  # the network ran the greedy rows only (benchmarks count)
    np.testing.assert_array_equal(mixed[explore], a1[explore])
    np.testing.assert_array_equal(mixed[~explore], greedy[~explore])

    assert mixed.dtype == np.int64
    edge = policy.act(obs[:3], np.zeros(3), np.array([0.0, 0.999999, 1.0]), 0.5)
    np.testing.assert_array_equal(edge, [0, 7, 7])

    def no_network(x):
        raise AssertionError("the exploring rows need no Q-values")

    policy.q_values = no_network  # every row explores: the network is not run
    np.testing.assert_array_equal(policy.act(obs, u_explore, u_action, 1.0), a1)
    with pytest.raises(ValueError, match="uniforms"):
        policy.act(obs, u_explore[:3], u_action, 0.1)
