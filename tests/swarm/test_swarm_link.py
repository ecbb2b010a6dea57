"""The link model on the real distributed system: `emberswarm run --link` against `emberswarm sim --link`."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

SCENARIO = ["--algo", "heuristic", "--drones", "6", "--ticks", "60", "--grid", "40", "--seed", "3"]


def _run(tmp_path, spec: str) -> dict:
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "emberswarm.cli", "run", *SCENARIO, "--drones-per-process", "2", "--link", spec,
           "--no-record", "--out", str(out), "--quiet", "--timeout", "150"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "summary.json").read_text())


def _sim(tmp_path, spec: str) -> dict:
    out = tmp_path / "sim.json"
    cmd = [sys.executable, "-m", "emberswarm.cli", "sim", *SCENARIO, "--link", spec, "--out", str(out), "--quiet"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text())


@pytest.mark.slow
def test_degraded_shared_map_gives_the_same_link_statistics_in_process_and_distributed(tmp_path):
    spec = "loss=0.3,latency=2,jitter=1,down.loss=0.5"
    run, sim = _run(tmp_path, spec), _sim(tmp_path, spec)
    assert run["map_mode"] == sim["map_mode"] == "shared"
    for direction, loss in (("up", 0.3), ("down", 0.5)):
        r, s = run["link"][direction], sim["link"][direction]
        n = r["sent"]
        assert n == 6 * 60
        frac = 1 - (r["dropped"]) / n
        assert abs(frac - (1 - loss)) <= 3 * math.sqrt(loss * (1 - loss) / n)  # the expected value
        for key in ("sent", "delivered", "dropped", "late", "bytes"):
            assert r[key] == s[key], (direction, key)  # lockstep: the same draws, message for message
    assert run["episodes"][0]["burned_total"] == sim["episodes"][0]["burned_total"]


@pytest.mark.slow
def test_gossip_between_drone_processes_matches_the_in_process_gossip(tmp_path):
    spec = "mode=gossip,loss=0.3,range=15,gossip_hops=2,latency=1"
    run, sim = _run(tmp_path, spec), _sim(tmp_path, spec)
    assert run["map_mode"] == "gossip"
    r, s = run["link"]["peer"], sim["link"]["peer"]
    assert r["sent"] > 1000
    # Drone processes never broadcast the reports of the last tick (no observation follows it): within 2 ticks.
    for key in ("sent", "delivered", "dropped", "bytes"):
        assert s[key] * (1 - 2 / 60) <= r[key] <= s[key], key
    assert abs(r["delivered_fraction"] - s["delivered_fraction"]) < 0.02
    assert run["episodes"][0]["seen_fraction"] == sim["episodes"][0]["seen_fraction"]
    assert run["distributed"]["rejected_total"] == 0


@pytest.mark.slow
def test_local_maps_fly_the_same_mission_in_process_and_distributed(tmp_path):
    run, sim = _run(tmp_path, "mode=local"), _sim(tmp_path, "mode=local")
    assert run["map_mode"] == "local"
    assert all(run["link"][d]["sent"] == 0 for d in ("up", "down", "peer"))
    for key in ("burned_per_interval", "seen_fraction", "burning_per_tick"):
        assert run["episodes"][0][key] == sim["episodes"][0][key], key
