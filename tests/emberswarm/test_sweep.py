"""One sweep, any executor: `--executor ray` gives what `local` gives (a local Ray started by the call), and bad
values are named in the error."""

import csv
import json
from pathlib import Path

import pytest
from safetensors.numpy import load_file

from emberswarm.cli import main
from emberswarm.sweep import Sweep

SCENARIO = Path(__file__).resolve().parent / "tiny_experiment.toml"
TINY = ["--ticks", "40", "--grid", "40", "--drones", "6", "--config", str(SCENARIO), "--quiet"]
TINY_TRAIN = """
[world]
grid = 30
ticks = 40
ignition_min_base_distance = 8
[drones]
count = 4
base_x = 4
base_y = 4
base_radius = 3.0
[train]
hidden = [16]
batch = 32
learning_starts = 64
target_sync = 50
episodes = 3
eval_every = 3
eval_episodes = 1
"""


def _square(x: int) -> int:
    return x * x


def test_local_sweeps_return_the_jobs_results_in_order():
    for workers in (1, 2):
        assert list(Sweep("local", workers).map(_square, range(7))) == [x * x for x in range(7)]


def _error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    return capsys.readouterr().err


def test_bad_sweep_values_name_their_flag(capsys, tmp_path):
    out = ["--out", str(tmp_path / "x")]
    err = _error(capsys, ["experiment", "paper", "--episodes", "1", *TINY, "--executor", "ray",
                          "--ray-address", "127.0.0.1:1", *out])
    assert "--ray-address 127.0.0.1:1" in err and "no Ray cluster answers" in err
    assert "--ray-address" in _error(capsys, ["experiment", "paper", *TINY, "--ray-address", "127.0.0.1:1", *out])
    assert "--ray-address 'nonsense'" in _error(capsys, ["experiment", "paper", *TINY, "--executor", "ray",
                                                         "--ray-address", "nonsense", *out])
    assert "--workers 0" in _error(capsys, ["experiment", "paper", *TINY, "--workers", "0", *out])
    assert "--seeds '1,1'" in _error(capsys, ["train", "--seeds", "1,1", *out])
    assert "--seed" in _error(capsys, ["train", "--seeds", "1,2", "--seed", "3", *out])


def _strip(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("command", "timing")}


@pytest.mark.slow
def test_experiment_paper_on_ray_equals_local(tmp_path):
    common = ["experiment", "paper", "--episodes", "2", *TINY, "--arms", "hg", "--workers", "2"]
    assert main([*common, "--out", str(tmp_path / "local")]) == 0
    assert main([*common, "--executor", "ray", "--out", str(tmp_path / "ray")]) == 0
    local, ray = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("local", "ray"))
    assert set(local["arms"]) == {"heuristic", "levy", "hg"}
    assert _strip(ray) == _strip(local)


def _log(run: Path) -> list[dict]:
    """The training log without its clock columns (wall_s, eval_s)."""
    return [{k: v for k, v in row.items() if k not in ("wall_s", "eval_s")}
            for row in csv.DictReader((run / "train_log.csv").open())]


@pytest.mark.slow
def test_train_seeds_on_ray_equals_local(tmp_path, capsys):
    scen = tmp_path / "tiny_train.toml"
    scen.write_text(TINY_TRAIN)
    common = ["train", "--config", str(scen), "--seeds", "1,2", "--workers", "2", "--quiet"]
    assert main([*common, "--out", str(tmp_path / "local")]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [s["seed"] for s in printed["seeds"]] == [1, 2] and all(s["episodes"] == 3 for s in printed["seeds"])
    assert main([*common, "--executor", "ray", "--out", str(tmp_path / "ray")]) == 0
    for seed in ("seed1", "seed2"):
        local, ray = tmp_path / "local" / seed, tmp_path / "ray" / seed
        assert len(_log(local)) == 3 and _log(ray) == _log(local)
        a, b = load_file(local / "policy.safetensors"), load_file(ray / "policy.safetensors")
        assert a.keys() == b.keys() and all((a[k] == b[k]).all() for k in a)
    # the two seeds are two runs, not one run twice
    assert _log(tmp_path / "local" / "seed1") != _log(tmp_path / "local" / "seed2")
