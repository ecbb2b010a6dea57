"""`emberswarm experiment comms`: the contract of its summary.json and figures, on a tiny study."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def test_comms_study_writes_summary_and_figures(tmp_path):
    out = tmp_path / "comms"
    cmd = [sys.executable, "-m", "emberswarm.cli", "experiment", "comms", "--algos", "heuristic", "--modes",
           "shared,gossip,local", "--loss", "0,1", "--latency", "0,3", "--episodes", "2", "--grid", "60",
           "--drones", "4", "--ticks", "40", "--workers", "2", "--out", str(out), "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["algos"] == ["heuristic"] and s["loss"] == [0.0, 1.0] and s["latency"] == [0, 3]
    cells = {(c["mode"], c["loss"], c["latency"]): c for c in s["cells"]}
    assert len(cells) == 2 * 2 * 2 + 1  # shared and gossip on the grid, local once
    for c in s["cells"]:
        assert len(c["episodes"]) == 2 and {"up", "down", "peer"} == set(c["link"])
        assert 0 <= c["success_rate"] <= 1 and c["burned_mean"] > 0
    # loss 1 cuts every map message; loss 0 delivers all; local sends nothing
    assert cells[("shared", 1.0, 0)]["link"]["up"]["delivered"] == 0
    assert cells[("shared", 0.0, 0)]["link"]["up"]["delivered_fraction"] == 1.0
    assert cells[("gossip", 1.0, 3)]["link"]["peer"]["delivered"] == 0
    assert cells[("local", 0.0, 0)]["messages_per_drone_tick"] == 0
    # common random numbers: every cell flies the same episode seeds
    seeds = {tuple(e["seed"] for e in c["episodes"]) for c in s["cells"]}
    assert len(seeds) == 1
    figures = ("burned_vs_loss.png", "success_vs_loss.png", "burned_vs_latency.png", "traffic.png")
    for fig in figures:
        assert (out / fig).stat().st_size > 10_000
    assert "| shared | 0 |" in (out / "tables.md").read_text()
    for fig in figures:
        (out / fig).unlink()
    r = subprocess.run([sys.executable, "-m", "emberswarm.cli", "experiment", "comms", "--replot", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert all((out / fig).is_file() for fig in figures)  # redrawn from summary.json alone


def test_comms_study_names_a_bad_argument(tmp_path):
    r = subprocess.run([sys.executable, "-m", "emberswarm.cli", "experiment", "comms", "--modes", "shared,radio",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "radio" in r.stderr
    r = subprocess.run([sys.executable, "-m", "emberswarm.cli", "experiment", "comms", "--loss", "0,1.5",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "1.5" in r.stderr


def test_paired_difference_is_the_mean_per_seed_difference_with_a_t_interval():
    from emberswarm.stats import paired_difference

    d = paired_difference([3.0, 5.0, 7.0], [1.0, 1.0, 1.0])
    half = 4.302652729911275 * 2.0 / 3 ** 0.5  # t(0.975, 2) * sd / sqrt(n)
    assert d["mean"] == 4.0 and d["n"] == 3
    assert d["ci95"][0] == pytest.approx(4.0 - half) and d["ci95"][1] == pytest.approx(4.0 + half)
