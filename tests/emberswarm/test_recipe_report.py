"""A recipe (several training seeds) is reported as the mean over its networks, with an interval that
includes their spread, and the network to ship is the one closest to the recipe's median."""

import json
from pathlib import Path

import numpy as np
import pytest

from core.config import TrainConfig
from core.seeds import validation_seeds
from emberswarm.cli import main
from emberswarm.recipe import hierarchical_ci, recipe_networks, recipe_paired
from trainer.dqn import DQN
from trainer.model_card import closest_to_median

SCENARIO = Path(__file__).resolve().parent / "tiny_experiment.toml"
TINY = ["--ticks", "40", "--grid", "40", "--drones", "6", "--config", str(SCENARIO)]


def test_the_interval_includes_the_training_seed_spread():
    # two networks, one +100 and one -100 on every seed: the seeds alone show no spread at all
    diff = np.array([[100.0] * 10, [-100.0] * 10])
    lo, hi = hierarchical_ci(diff)
    assert lo == pytest.approx(-100) and hi == pytest.approx(100)
    p = recipe_paired(diff + 50, np.full(10, 50.0))
    assert p["per_network_mean"] == [100.0, -100.0] and p["spread"] == [-100.0, 100.0] and p["mean"] == 0.0
    one = hierarchical_ci(diff[:1] + np.arange(10))  # one network: the plain episode bootstrap
    assert one[0] < 104.5 < one[1]


def test_the_shipped_network_is_the_closest_to_the_median():
    assert closest_to_median({"seed1": 4200.0, "seed2": 3900.0, "seed3": 4000.0}) == "seed3"
    assert closest_to_median({"seed1": 10.0, "seed2": 30.0}) == "seed1"  # even: both equally far, the lower


def test_experiment_paper_reports_a_recipe_over_its_networks(tmp_path):
    nets = tmp_path / "recipe"
    for s in (1, 2):  # two tiny "training seeds" of one recipe, as `train --out DIR/seedS` leaves them
        (nets / f"seed{s}").mkdir(parents=True)
        DQN(TrainConfig(hidden=[16]), seed=s, obs_dim=54).save_policy(nets / f"seed{s}" / "policy.safetensors")
    assert [p.parent.name for p in recipe_networks(nets)] == ["seed1", "seed2"]
    out = tmp_path / "out"
    assert main(["experiment", "paper", "--episodes", "3", *TINY, "--workers", "2", "--quiet", "--seed-set",
                 "validation", "--arms", "hg,rl,lambda_0.25", "--policies", str(nets), "--rl-policies", str(nets),
                 "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert sorted(s["arms"]) == ["heuristic", "hg", "lambda_0.25", "levy", "rl"]  # --arms, and the references
    assert s["seed_set"] == "validation" and s["seeds"] == validation_seeds(3)
    assert s["arms"]["heuristic"]["seeds"] == validation_seeds(3)
    heuristic = np.array(s["arms"]["heuristic"]["burned_total"], dtype=float)
    for arm in ("hg", "rl", "lambda_0.25"):
        by_net = np.array(s["arms"][arm]["burned_total_by_network"], dtype=float)
        assert by_net.shape == (2, 3) and s["arms"][arm]["networks"] == 2
        p = s["paired"][arm]
        assert p["per_network_mean"] == pytest.approx((by_net - heuristic).mean(axis=1).tolist())
        assert p["mean"] == pytest.approx((by_net - heuristic).mean())
        assert p["ci95"][0] <= p["mean"] <= p["ci95"][1] and p["networks"] == 2
    assert "Recipes: each network's mean difference" in (out / "report.md").read_text()


def test_experiment_ablation_takes_a_recipe_folder_for_an_arm(tmp_path):
    pol = tmp_path / "pol"
    (pol / "hg_ours").mkdir(parents=True)  # "ours" as a recipe of two networks, the others single files
    for s in (1, 2):
        DQN(TrainConfig(hidden=[16]), seed=s, obs_dim=54).save_policy(pol / "hg_ours" / f"seed{s}.safetensors")
    for name in ("obs_paper", "reward_paper", "paper_dqn"):
        DQN(TrainConfig(hidden=[16]), seed=7, obs_dim=54).save_policy(pol / f"{name}.safetensors")
    out = tmp_path / "out"
    assert main(["experiment", "ablation", "--policies", str(pol), "--episodes", "2", *TINY, "--workers", "2",
                 "--quiet", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    ours = np.array(s["burned_total_by_network"]["hg_ours"], dtype=float)
    assert ours.shape == (2, 2) and len(s["policies"]["hg_ours"]) == 2
    row = s["rows"]["all"]
    off = np.array(s["burned_total"]["hg_paper_dqn"], dtype=float)
    assert row["networks_on"] == 2 and row["networks_off"] == 1
    assert row["paired_mean"] == pytest.approx(ours.mean() - off.mean())
    assert row["ci95"][0] <= row["paired_mean"] <= row["ci95"][1]


def test_the_model_card_ships_the_run_closest_to_the_validation_median(tmp_path):
    from trainer.model_card import ship

    runs = []
    for s in (1, 2, 3):
        run = tmp_path / f"hg-seed{s}"
        run.mkdir()
        DQN(TrainConfig(hidden=[8]), seed=s, obs_dim=54).save_policy(run / "policy.safetensors")
        (run / "train_log.csv").write_text("episode,wall_s,updates,eval_burned_hg,eval_burned_heuristic\n"
                                           f"0,1.0,10,{100 * s},50\n1,1.0,20,{90 * s},50\n")
        runs.append(run)
    summary = {"seed_set": "validation", "networks": {"hg": [str(r / "policy.safetensors") for r in runs]},
               "arms": {"hg": {"burned_total_by_network": [[400, 500], [300, 300], [100, 200]]}}}
    (tmp_path / "val.json").write_text(json.dumps(summary))
    shipped = ship("hg", runs, models=tmp_path / "models", validation=tmp_path / "val.json")
    assert shipped["chosen"] == "hg-seed2" and shipped["validation"] == {"hg-seed1": 450.0, "hg-seed2": 300.0,
                                                                         "hg-seed3": 150.0}
    assert (tmp_path / "models" / shipped["seeds"][0]["log"]).read_text() == (runs[0] / "train_log.csv").read_text()
    # runs kept inside models/ (a recipe's folder) are named where they are, not copied into models/runs/
    kept = ship("hg", runs, models=tmp_path)
    assert [r["log"] for r in kept["seeds"]] == [f"hg-seed{s}/train_log.csv" for s in (1, 2, 3)]
    summary["seed_set"] = "test"
    (tmp_path / "test.json").write_text(json.dumps(summary))
    with pytest.raises(ValueError, match="validation set"):
        ship("hg", runs, models=tmp_path / "models", validation=tmp_path / "test.json")


def test_experiment_paper_names_an_unknown_arm():
    assert main(["experiment", "paper", "--episodes", "1", *TINY, "--arms", "hg,lambda_0.3", "--quiet", "--out",
                 "/tmp/emberswarm-never-written"]) == 2


def test_two_recipe_summaries_compare_on_their_common_seeds(tmp_path):
    from emberswarm.recipe import compare_summaries, recipe_difference

    on, off = np.array([[10, 12, 9], [11, 13, 8]]), np.array([[12, 12, 12]])
    for name, arr in (("on", on), ("off", off)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "summary.json").write_text(json.dumps({"seeds": [1, 2, 3], "arms": {
            "hg": {"burned_total_by_network": arr.tolist(), "burned_total": arr.reshape(-1).tolist()}}}))
    got = compare_summaries(tmp_path / "on", tmp_path / "off", ["hg"])["arms"]["hg"]
    assert got == recipe_difference(on, off)
    assert got["paired_mean"] == pytest.approx(on.mean() - 12) and got["networks_on"] == 2
    (tmp_path / "off" / "summary.json").write_text(json.dumps({"seeds": [1, 2, 4], "arms": {}}))
    with pytest.raises(ValueError, match="same seeds"):
        compare_summaries(tmp_path / "on", tmp_path / "off", ["hg"])
