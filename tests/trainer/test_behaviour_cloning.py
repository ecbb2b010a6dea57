"""train.init = "heuristic": the behaviour-cloned network picks the heuristic's move on held-out states, and
DQfD's margin loss is what its formula says."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agent.heuristic import HeuristicPolicy
from agent.learned import FusionPolicy
from core.actions import MODE_RETURN
from core.config import load
from core.observation import OBS_DIMS
from trainer.dqn import DQN
from trainer.train import pretrain_on_heuristic
from world.engine import Engine

TINY = load(None, {"world": {"grid": 40, "ticks": 150}, "drones": {"count": 8, "base_x": 4, "base_y": 4},
                   "observation": {"kind": "guided"},
                   "train": {"hidden": [64, 64], "batch": 256, "replay_size": 100_000, "init": "heuristic",
                             "bc_episodes": 3, "bc_updates": 1500}})


def test_the_cloned_network_picks_the_heuristics_move_on_held_out_states():
    dqn = DQN(TINY.train, seed=1, obs_dim=OBS_DIMS["guided"])
    stats = pretrain_on_heuristic(TINY, dqn, progress=False)
    assert dqn.updates == TINY.train.bc_updates and stats["transitions"] == len(dqn.replay) > 0
    net = dqn.numpy_policy()
    encoder, heuristic = FusionPolicy(TINY, net, 0.0, 0.0), HeuristicPolicy(TINY)
    agree = []
    for seed in (12345, 777):  # held out: no pre-training rollout flew these seeds
        engine = Engine(TINY, seed)
        for _ in range(TINY.world.ticks):
            obs = engine.observe()
            acting = engine.state.alive & (engine.state.mode != MODE_RETURN)
            move = heuristic.act(obs, seed).move
            agree.append((net.greedy(encoder.features(obs, seed)) == move)[acting])
            engine.tick(lambda o: heuristic.act(o, seed), obs=obs)  # noqa: B023
    assert np.mean(np.concatenate(agree)) >= 0.90


def test_margin_loss_is_dqfds_formula_on_labelled_rows_only():
    dqn = DQN(TINY.train.__class__(hidden=[8], margin_gap=0.8), seed=0, obs_dim=3, n_actions=4)
    q = torch.tensor([[1.0, 0.5, 0.0, 0.9], [0.0, 2.0, 0.0, 0.0], [5.0, 0.0, 0.0, 0.0]])
    expert = np.array([0, 1, -1])
    # row 0: max(1.0, 0.5 + 0.8, 0.8, 0.9 + 0.8) - 1.0 = 0.7; row 1: max(0.8, 2.0, 0.8, 0.8) - 2.0 = 0; row 2 unlabelled
    assert float(dqn.margin_loss(q, expert)) == pytest.approx(0.35, abs=1e-6)
    assert float(dqn.margin_loss(q, np.array([-1, -1, -1]))) == 0.0
