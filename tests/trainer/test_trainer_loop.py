"""The in-process training loop: it learns something, and it resumes where it stopped."""

import csv

import numpy as np
import pytest

from agent.learned import FusionPolicy
from agent.qnetwork import NumpyQNetwork
from core.config import Config
from trainer.train import train
from world.episode import run_episode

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


def test_evaluation_columns_on_seeds_disjoint_from_training(tmp_path):
    from core.counter_rng import episode_seed
    from trainer.train import LOG_FIELDS, evaluation_seeds, training_seed

    cfg = SMALL.replace(world={"ticks": 30}, train={"episodes": 3, "learning_starts": 64, "eval_every": 2,
                                                    "eval_episodes": 2})
    train(cfg, tmp_path, seed=4, progress=False)
    rows = list(csv.DictReader((tmp_path / "train_log.csv").open()))
    for col in ("eval_burned_hg", "eval_burned_rl", "eval_burned_heuristic", "td_loss", "q_mean", "epsilon"):
        assert col in LOG_FIELDS and col in rows[0]
    import torch

    from agent.qnetwork import NumpyQNetwork
    from trainer.host import resolve_precision

    # how it was trained: the precision "auto" resolved to on this host
    expect = resolve_precision(cfg.train.precision, torch.device("cpu"))
    assert NumpyQNetwork.load(tmp_path / "policy.safetensors").metadata["precision"] == expect
    evaluated = [int(r["episode"]) for r in rows if r["eval_burned_hg"]]
    assert evaluated == [1, 2]  # every eval_every episodes, and after the last
    for r in rows:
        if r["eval_burned_hg"]:
            assert float(r["eval_burned_hg"]) >= 0 and float(r["eval_burned_rl"]) >= 0
            assert float(r["eval_burned_heuristic"]) >= 0
        # the evaluation's own seconds: inside the episode's wall time, and 0 where none ran
        assert (0 < float(r["eval_s"]) <= float(r["wall_s"])) if r["eval_burned_hg"] else float(r["eval_s"]) == 0
    evals = set(evaluation_seeds(50))
    assert len(evals) == 50
    for s in range(4):
        assert evals.isdisjoint(training_seed(s, k) for k in range(2000))
    assert evals.isdisjoint(episode_seed(b, k) for b in range(4) for k in range(100))  # nor sim's seeds


def test_the_greedy_evaluation_is_what_the_heuristic_and_the_network_fly(tmp_path):
    """eval_burned_heuristic equals a plain heuristic episode on the first evaluation seed when one seed is used."""
    from agent.heuristic import HeuristicPolicy
    from trainer.train import burned, evaluation_seeds

    cfg = SMALL.replace(world={"ticks": 30}, train={"episodes": 1, "learning_starts": 64, "eval_every": 1,
                                                    "eval_episodes": 1})
    train(cfg, tmp_path, seed=0, progress=False)
    row = list(csv.DictReader((tmp_path / "train_log.csv").open()))[-1]
    seed = evaluation_seeds(1)[0]
    assert float(row["eval_burned_heuristic"]) == burned(cfg, HeuristicPolicy(cfg), seed)
    trained = NumpyQNetwork.load(tmp_path / "policy.safetensors")
    assert float(row["eval_burned_rl"]) == burned(cfg, FusionPolicy(cfg, trained, 1.0, 0.0), seed)


def test_best_policy_is_the_network_of_the_lowest_evaluation(tmp_path):
    """Early stopping on the learning curve: best_policy.safetensors flies what its evaluation scored, and
    that score is the lowest (the earliest of equals) in train_log.csv."""
    import json

    from trainer.train import burned, evaluation_seeds

    cfg = SMALL.replace(world={"ticks": 30}, train={"episodes": 4, "learning_starts": 64, "eval_every": 1,
                                                    "eval_episodes": 1})
    train(cfg, tmp_path, seed=2, progress=False)
    rows = [r for r in csv.DictReader((tmp_path / "train_log.csv").open()) if r["eval_burned_hg"]]
    scores = [float(r["eval_burned_hg"]) for r in rows]
    best = json.loads((tmp_path / "best.json").read_text())
    assert best["eval_burned_hg"] == min(scores)
    assert best["episode"] == int(rows[scores.index(min(scores))]["episode"])
    kept = NumpyQNetwork.load(tmp_path / "best_policy.safetensors")
    hg = FusionPolicy(cfg, kept, cfg.train.fusion_lambda, 0.0)
    assert burned(cfg, hg, evaluation_seeds(1)[0]) == best["eval_burned_hg"]
