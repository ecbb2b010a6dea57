"""The online trainer learns: `run --train` missions from random weights lower the burned cells of the greedy
evaluation (the same evaluation as `train`)."""

import csv
from pathlib import Path

import pytest

from emberswarm.cli import main

SCENARIO = Path(__file__).resolve().parents[1] / "online_train.toml"


@pytest.mark.slow
def test_online_trainer_improves_the_greedy_evaluation(tmp_path):
    assert main(["experiment", "online", "--config", str(SCENARIO), "--missions", "2", "--out", str(tmp_path),
                 "--quiet"]) == 0
    rows = list(csv.DictReader((tmp_path / "online_log.csv").open()))
    assert [int(r["mission"]) for r in rows] == [-1, 0, 1]
    assert int(rows[1]["transitions"]) > 0 and int(rows[2]["transitions"]) > int(rows[1]["transitions"])
    assert int(rows[2]["updates"]) > int(rows[1]["updates"]) > 0
    # A realtime trainer makes as many updates as the machine's load lets it (2026-12-21: 99 + 149 in one suite run
    # under load, 149 + 149 alone), and a 3-episode greedy evaluation is not monotone in them (that run: 178 ->
    # 161 -> 178).  So what must hold is that training takes the evaluation below where the random weights
    # left it, not that the last of two missions is the lowest.
    first = float(rows[0]["eval_burned_hg"])
    trained = [float(r["eval_burned_hg"]) for r in rows[1:]]
    assert min(trained) < first, (first, trained)
    assert (tmp_path / "online_vs_inprocess.png").exists()
    assert (tmp_path / "inprocess" / "train_log.csv").exists()
