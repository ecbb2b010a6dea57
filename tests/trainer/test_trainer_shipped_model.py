"""The policy in models/ is the one its model card describes, and the rl/hg policies load it by default."""

from pathlib import Path

import numpy as np

from agent.factory import make_policy
from agent.learned import DEFAULT_MODEL
from agent.qnetwork import NumpyQNetwork
from emberswarm.config import Config
from trainer.model_card import recorded_sha256, sha256

MODELS = Path(__file__).resolve().parents[2] / "models"


def test_shipped_model_matches_its_model_card():
    assert DEFAULT_MODEL.exists(), f"{DEFAULT_MODEL} is missing"
    assert sha256(DEFAULT_MODEL) == recorded_sha256(MODELS / "README.md")


def test_shipped_model_is_the_paper_network_and_acts():
    net = NumpyQNetwork.load(DEFAULT_MODEL)
    assert (net.obs_dim, net.hidden, net.n_actions) == (54, [1024, 512], 8)
    q = net.q_values(np.random.default_rng(0).random((5, 54), dtype=np.float32))
    assert q.shape == (5, 8) and np.isfinite(q).all()
    for algo in ("rl", "hg"):
        assert make_policy(algo, Config()).qnet.hidden == [1024, 512]
