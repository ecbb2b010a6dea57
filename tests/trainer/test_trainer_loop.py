"""The in-process training loop: it learns something, and it resumes where it stopped."""

import csv

import numpy as np
import pytest

from agent.learned import FusionPolicy
from agent.qnetwork import NumpyQNetwork
from emberswarm.config import Config
from emberswarm.simulate import run_episode
from trainer.train import train

SMALL = Config().replace(
    world={"grid": 40, "ticks": 100}, drones={"count": 8, "base_radius": 3.0, "base_x": 4, "base_y": 4},
    train={"hidden": [64, 64], "batch": 64, "learning_starts": 256, "target_sync": 200, "episodes": 10,
           "collect": "rl", "publish_every": 20, "lr": 1e-3, "replay_size": 20000})


def _mean_return(cfg, qnet, seeds):
    policy = FusionPolicy(cfg, qnet, 1.0, 0.0, name="rl")
    totals = []
    for seed in seeds:
        rewards: list[float] = []

        def record(state, events, rewards=rewards):
            rewards.append(float(state.reward.mean()))

        run_episode(cfg, policy, seed, on_tick=record)
        totals.append(sum(rewards))
    return float(np.mean(totals))


@pytest.mark.slow
def test_short_training_improves_return_on_held_out_seeds(tmp_path):
    from trainer.dqn import DQN

    untrained = DQN(SMALL.train, seed=0).numpy_policy()
    train(SMALL, tmp_path, seed=0, progress=False)
    trained = NumpyQNetwork.load(tmp_path / "policy.safetensors")
    held_out = [10_001, 10_002, 10_003]
    before, after = _mean_return(SMALL, untrained, held_out), _mean_return(SMALL, trained, held_out)
    assert after > before + 1.0, (before, after)
    for name in ("policy.safetensors", "trainer.pt", "train_log.csv", "training_curve.png"):
        assert (tmp_path / name).exists()


def test_resume_continues_the_log_and_counters(tmp_path):
    cfg = SMALL.replace(world={"ticks": 30}, train={"episodes": 2, "learning_starts": 64})
    train(cfg, tmp_path, seed=1, progress=False)
    dqn = train(cfg.replace(train={"episodes": 3}), tmp_path, seed=1, resume=True, progress=False)
    rows = list(csv.DictReader((tmp_path / "train_log.csv").open()))
    assert [int(r["episode"]) for r in rows] == [0, 1, 2]
    assert dqn.episode == 3
    assert int(rows[-1]["updates"]) == dqn.updates > int(rows[1]["updates"])
