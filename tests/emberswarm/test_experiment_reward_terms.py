"""`experiment reward-terms`: each arm's return split into the reward's terms, on training seeds."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from agent.heuristic import HeuristicPolicy
from core.config import load
from core.seeds import reserved_seeds, training_seed
from world.episode import run_episode
from world.reward import TERMS


def test_terms_add_up_to_the_episode_return_and_counts_are_the_worlds(tmp_path):
    from core.config import TrainConfig
    from trainer.dqn import DQN

    net = tmp_path / "net.safetensors"
    DQN(TrainConfig(hidden=[16]), seed=1, obs_dim=54).save_policy(net)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "emberswarm.cli", "experiment", "reward-terms", "--arms", f"heuristic,net={net}",
           "--config", "tests/emberswarm/tiny_experiment.toml", "--grid", "40", "--drones", "6", "--ticks", "60",
           "--seed", "2", "--episodes", "2", "--workers", "2", "--out", str(out), "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    seeds = summary["seeds"]
    assert seeds == [training_seed(2, 0), training_seed(2, 1)]
    assert not set(seeds) & reserved_seeds()
    assert set(summary["arms"]) == {"heuristic", "net"}
    # An independent replay of the heuristic's first episode: the world's own reward and drop counts.
    cfg = load("tests/emberswarm/tiny_experiment.toml",
               {"world": {"grid": 40, "ticks": 60}, "drones": {"count": 6}})
    rewards, put_out = [], []
    ep = run_episode(cfg, HeuristicPolicy(cfg), seeds[0],
                     on_tick=lambda s, e: (rewards.append(s.reward.sum()), put_out.append(e.put_out_by.sum())))
    got = summary["arms"]["heuristic"]["episodes"][0]
    assert got["burned"] == ep.record["burned_total"]
    assert got["return"] == pytest.approx(float(np.sum(rewards)) / 6, abs=1e-3)
    assert sum(got["terms"].values()) == pytest.approx(got["return"], abs=1e-9)
    assert got["counts"]["put_out"] == pytest.approx(float(np.sum(put_out)) / 6)
    assert set(got["terms"]) == set(TERMS) and got["terms"]["new"] > 0
    assert "| heuristic |" in (out / "report.md").read_text()


def test_a_bad_arm_is_named():
    r = subprocess.run([sys.executable, "-m", "emberswarm.cli", "experiment", "reward-terms", "--arms", "greedy",
                        "--out", "/tmp/never"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "'greedy'" in r.stderr


def test_a_reserved_seed_is_refused_before_anything_flies(tmp_path, monkeypatch):
    import core.seeds as seeds
    from core.seeds import validation_seeds
    from emberswarm.experiments.reward_terms import run_reward_terms

    monkeypatch.setattr(seeds, "training_seed", lambda seed, episode: validation_seeds(1)[0])
    with pytest.raises(ValueError, match="validation/test/paper seed"):
        run_reward_terms(load(None), tmp_path, {"heuristic": None}, episodes=1, progress=False)
    assert not (tmp_path / "summary.json").exists()
