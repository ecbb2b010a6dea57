"""`emberswarm experiment paper`, `sensing` and `ablation`: the contract of their outputs, on tiny runs."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from emberswarm.cli import main
from emberswarm.experiments.paper import paired
from emberswarm.stats import bootstrap_ci
from trainer.dqn import DQN

SCENARIO = Path(__file__).resolve().parent / "tiny_experiment.toml"
TINY = ["--ticks", "40", "--grid", "40", "--drones", "6", "--config", str(SCENARIO)]


@pytest.fixture(scope="module")
def tiny_policies(tmp_path_factory):
    """A paper-width (54-input) and an extended (136-input) random network of the paper's shape."""
    from core.config import TrainConfig

    d = tmp_path_factory.mktemp("policies")
    DQN(TrainConfig(hidden=[16]), seed=1, obs_dim=54).save_policy(d / "rl.safetensors", {"collect": "rl"})
    DQN(TrainConfig(hidden=[16]), seed=2, obs_dim=136).save_policy(d / "hg.safetensors", {"collect": "hg"})
    return d


def test_experiment_paper_writes_coverage_paired_and_the_success_curve(tmp_path, tiny_policies):
    assert main(["experiment", "paper", "--episodes", "3", *TINY, "--workers", "1", "--quiet",
                 "--policy", str(tiny_policies / "hg.safetensors"),
                 "--rl-policy", str(tiny_policies / "rl.safetensors"), "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    for arm in ("heuristic", "levy", "rl", "hg"):
        assert set(s["coverage"][arm]) == {"51", "151", "351"}
        assert 0 <= s["coverage"][arm]["351"] <= 1
    diff = np.array(s["arms"]["hg"]["burned_total"]) - np.array(s["arms"]["heuristic"]["burned_total"])
    assert s["paired"]["hg"]["mean"] == pytest.approx(diff.mean())
    lo, hi = s["paired"]["hg"]["ci95"]
    assert lo <= diff.mean() <= hi
    assert "heuristic" not in s["paired"] and not any(a.startswith("drones_") for a in s["paired"])
    assert set(s["paired_vs_levy"]) == {"heuristic", "rl", "hg"}
    curve = s["success_vs_limit"]
    assert len(curve["limits"]) == len(curve["hg"]) and curve["hg"] == sorted(curve["hg"])  # monotone in the limit
    for name in ("fig7_coverage.png", "success_vs_limit.png", "report.md", "table2.md"):
        assert (tmp_path / name).exists(), name
    (tmp_path / "report.md").unlink()
    assert main(["experiment", "paper", "--replot", "--out", str(tmp_path)]) == 0
    assert "Paired difference" in (tmp_path / "report.md").read_text()


def test_bootstrap_ci_and_paired_are_what_they_say():
    diff = np.array([-3.0, -1.0, 0.0, 2.0, -4.0, -2.0])
    lo, hi = bootstrap_ci(diff)
    assert lo < diff.mean() < hi and lo >= diff.min() and hi <= diff.max()
    assert bootstrap_ci(np.full(5, 7.0)) == [7.0, 7.0]
    arms = {"heuristic": {"burned_total": [10, 20, 30]}, "hg": {"burned_total": [9, 22, 25]},
            "drones_10": {"burned_total": [1, 2, 3]}}
    p = paired(arms)
    assert set(p) == {"hg"} and p["hg"]["mean"] == pytest.approx(-4 / 3) and p["hg"]["lower_than_reference"] == 2


def test_experiment_sensing_chooses_within_the_detection_window(tmp_path):
    assert main(["experiment", "sensing", "--episodes", "1", *TINY, "--workers", "1", "--quiet",
                 "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["chosen"]["seen_radius"] <= 3 and s["chosen"]["boundary"] in ("absorbing", "reflecting")
    assert s["paper"] == {"51": 0.18, "151": 0.78, "351": 0.96}
    for r in s["readings"]:
        assert all(r["coverage"][t] <= r["reach_bound"][t] + 1e-9 for t in r["coverage"])  # no policy beats it
    assert (tmp_path / "sensing_calibration.png").exists()


def test_experiment_ablation_rows_are_paired(tmp_path, tiny_policies):
    pol = tmp_path / "pol"
    pol.mkdir()
    for name in ("hg_ours", "obs_paper", "reward_paper", "paper_dqn"):
        src = "hg.safetensors" if name in ("hg_ours", "reward_paper") else "rl.safetensors"
        shutil.copy(tiny_policies / src, pol / f"{name}.safetensors")
    assert main(["experiment", "ablation", "--policies", str(pol), "--episodes", "2", *TINY, "--workers", "1",
                 "--quiet", "--out", str(tmp_path / "out")]) == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    for row in s["rows"].values():
        on, off = np.array(s["burned_total"][row["on"]]), np.array(s["burned_total"][row["off"]])
        assert row["paired_mean"] == pytest.approx((on - off).mean()) and row["n"] == 2
    assert Path(tmp_path / "out" / "table.md").read_text().count("\n") == 2 + len(s["rows"])
    assert main(["experiment", "ablation", "--out", str(tmp_path / "x"), "--quiet"]) == 2  # --policies missing
