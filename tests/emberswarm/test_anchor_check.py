"""`python -m emberswarm.anchor_check`: how often a network's greedy move is the heuristic's, on its states."""

import json

import numpy as np
import torch

from core.config import Config
from core.observation import OBS_DIMS
from emberswarm import anchor_check
from trainer.qnet import QNetwork, save_policy


def test_an_untrained_residual_network_agrees_everywhere_and_a_cancelled_prior_nowhere_near(tmp_path):
    cfg = Config().replace(world={"grid": 40, "ticks": 40}, drones={"count": 8, "base_x": 4, "base_y": 4},
                           observation={"kind": "guided"})
    x, moves, fire = anchor_check.heuristic_states(cfg, seed=3, ticks=40, every=2)
    assert len(x) == 20 * 8 and x.shape[1] == OBS_DIMS["guided"]
    anchored = QNetwork(OBS_DIMS["guided"], 8, [16], residual_scale=1.0)
    cancelled = QNetwork(OBS_DIMS["guided"], 8, [16], residual_scale=1.0)
    with torch.no_grad():  # a last layer that reads the scores and subtracts them: learned = -prior (+ a constant)
        cancelled.layers[0].weight.zero_()
        cancelled.layers[0].bias.fill_(50.0)
        cancelled.layers[0].weight[:8, 54:62] = torch.eye(8)  # hidden unit i = score_i + 50 > 0
        cancelled.layers[-1].weight.zero_()
        cancelled.layers[-1].weight[:, :8] = -torch.eye(8)
    paths = {name: save_policy(net, tmp_path / f"{name}.safetensors")
             for name, net in (("anchored", anchored), ("cancelled", cancelled))}
    out = tmp_path / "check.json"
    assert anchor_check.main([f"{k}={v}" for k, v in paths.items()] + ["--ticks", "40", "--every", "2",
                                                                        "--out", str(out)]) == 0
    arms = json.loads(out.read_text())["arms"]
    assert arms["anchored"]["agreement"] == 1.0 and arms["anchored"]["learned_range_mean"] == 0
    assert arms["cancelled"]["corr_learned_prior"] < -0.99 and arms["cancelled"]["agreement"] < 0.5
    assert np.isclose(arms["cancelled"]["learned_range_mean"], arms["cancelled"]["prior_range_mean"], rtol=1e-3)
