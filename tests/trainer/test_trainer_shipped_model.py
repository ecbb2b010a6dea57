"""The policies in models/ are the ones their model card describes, and rl / hg load them by default."""

from pathlib import Path

import numpy as np
import pytest

from agent.factory import make_policy
from agent.learned import DEFAULT_MODEL, DEFAULT_RL_MODEL
from agent.qnetwork import NumpyQNetwork
from core.config import Config
from trainer.model_card import recorded_sha256, sha256

MODELS = Path(__file__).resolve().parents[2] / "models"


@pytest.mark.parametrize("path", [DEFAULT_MODEL, DEFAULT_RL_MODEL])
def test_shipped_models_match_their_model_card(path):
    assert path.exists(), f"{path} is missing"
    assert sha256(path) == recorded_sha256(MODELS / "README.md", path.name)


def test_the_two_shipped_policies_differ():
    assert sha256(DEFAULT_MODEL) != sha256(DEFAULT_RL_MODEL)
    hg, rl = NumpyQNetwork.load(DEFAULT_MODEL), NumpyQNetwork.load(DEFAULT_RL_MODEL)
    assert hg.metadata.get("collect") == "hg" and rl.metadata.get("collect") == "rl"


def test_algo_rl_loads_madqn_and_hg_loads_hg_madqn():
    x = np.random.default_rng(0).random((5, NumpyQNetwork.load(DEFAULT_RL_MODEL).obs_dim), dtype=np.float32)
    for algo, path in (("rl", DEFAULT_RL_MODEL), ("hg", DEFAULT_MODEL)):
        policy = make_policy(algo, Config())
        want = NumpyQNetwork.load(path)
        assert policy.qnet.hidden == [1024, 512] == want.hidden
        assert np.array_equal(policy.qnet.q_values(x), want.q_values(x))
        assert np.isfinite(policy.qnet.q_values(x)).all()
