"""`emberswarm experiment link-train`: policies flown under the scenario's link and the perfect one, paired."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from core.config import ConfigError
from emberswarm.experiments.link_train import parse_arms

SHIPPED = "models/hg-madqn.safetensors"
OTHER = "models/madqn.safetensors"  # another network, as a second training seed would be


def test_link_train_pairs_every_arm_with_the_first_on_the_same_seeds_under_both_links(tmp_path):
    out, recipe = tmp_path / "lt", tmp_path / "recipe"
    recipe.mkdir()
    shutil.copy(SHIPPED, recipe / "a.safetensors")
    shutil.copy(OTHER, recipe / "b.safetensors")
    cmd = [sys.executable, "-m", "emberswarm.cli", "experiment", "link-train", "--arms",
           f"shipped={SHIPPED},again={SHIPPED},other={OTHER},recipe={recipe},heuristic",
           "--link", "loss=0.5,latency=2", "--episodes", "3",
           "--config", "tests/emberswarm/tiny_experiment.toml", "--grid", "40", "--drones", "4", "--ticks", "40",
           "--workers", "2", "--out", str(out), "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["link"]["loss"] == 0.5 and s["link"]["latency"] == 2 and s["reference"] == "shipped"
    assert s["arms"]["heuristic"]["policy"] is None and len(s["arms"]["shipped"]["sha256"]) == 64
    assert set(s["conditions"]) == {"link", "perfect"} and len(s["seeds"]) == 3
    for cond in s["conditions"].values():
        # the same network on the same seeds flies the same episodes: a paired difference of exactly 0
        assert cond["again"]["burned"] == cond["shipped"]["burned"]
        assert cond["again"]["minus_reference"]["mean"] == 0 and cond["shipped"]["minus_reference"] is None
        h = cond["heuristic"]
        assert h["minus_reference"]["mean"] == pytest.approx(h["burned_mean"] - cond["shipped"]["burned_mean"])
        assert all(b > 0 for b in h["burned"])
        # a recipe arm: each of its networks flies every seed, and its burned cells are their mean per seed
        r = cond["recipe"]
        assert r["burned_by_network"] == [cond["shipped"]["burned"], cond["other"]["burned"]]
        pairs = zip(cond["shipped"]["burned"], cond["other"]["burned"], strict=True)
        assert r["burned"] == [(a + b) / 2 for a, b in pairs]
        assert r["recipe_minus_heuristic"]["networks"] == 2
        assert r["recipe_minus_heuristic"]["mean"] == pytest.approx(r["burned_mean"] - h["burned_mean"])
        lo, hi = r["recipe_minus_reference"]["spread"]
        assert lo == 0 or hi == 0  # one of its networks is the reference's
    assert [n["sha256"] for n in s["arms"]["recipe"]["networks"]] == [s["arms"]["shipped"]["sha256"],
                                                                     s["arms"]["other"]["sha256"]]
    table = (out / "tables.md").read_text()
    assert "loss=0.5, latency=2" in table and "| again |" in table and "perfect link" in table
    assert "Against the heuristic:" in table
    assert "`recipe` (2 networks)" in table and table.count("]†") == 4  # its two rows, under both links
    (out / "tables.md").unlink()
    r = subprocess.run([sys.executable, "-m", "emberswarm.cli", "experiment", "link-train", "--replot", "--out",
                        str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "tables.md").read_text() == table  # the tables come from summary.json alone


@pytest.mark.parametrize("spec, why", [("shipped=" + SHIPPED, "at least two"), ("x", "NAME=POLICY"),
                                       ("a=nope.safetensors,heuristic", "does not exist"),
                                       (f"a={SHIPPED},a={SHIPPED}", "twice")])
def test_bad_arms_are_refused_with_the_reason(spec, why):
    with pytest.raises((ConfigError, FileNotFoundError), match=why):
        parse_arms(spec)
