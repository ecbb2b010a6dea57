"""The `emberswarm sim` contract end to end: results.json fields and final.npz arrays."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from agent.factory import make_policy
from core.config import load
from core.counter_rng import episode_seed
from emberswarm.cli import main
from emberswarm.simulate import config_for_algo, run

EPISODE_KEYS = {"seed", "burned_per_interval", "payload_per_interval", "burned_total", "seen_fraction", "success",
                "ticks"}
SUMMARY_KEYS = {"burned_per_interval_mean", "burned_per_interval_std", "payload_per_interval_mean", "success_rate"}
TICKS, INTERVAL, GRID, DRONES, SEED = 120, 50, 48, 6, 3


@pytest.fixture
def scenario(tmp_path):
    f = tmp_path / "tiny.toml"
    f.write_text(f"[world]\nignitions = 3\nignition_min_base_distance = 15\n[metrics]\ninterval = {INTERVAL}\n"
                 "success_burned_limit = 200\n")
    return f


def _sim(tmp_path, scenario, algo, episodes=2):
    out, npz = tmp_path / algo / "results.json", tmp_path / algo / "final.npz"
    rc = main(["sim", "--algo", algo, "--episodes", str(episodes), "--ticks", str(TICKS), "--grid", str(GRID),
               "--drones", str(DRONES), "--seed", str(SEED), "--config", str(scenario), "--out", str(out),
               "--save-state", str(npz), "--quiet"])
    assert rc == 0
    return json.loads(out.read_text()), np.load(npz)


@pytest.mark.parametrize("algo", ["heuristic", "levy", "none"])
def test_sim_writes_the_contract(tmp_path, scenario, algo, capsys):
    res, npz = _sim(tmp_path, scenario, algo)
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed["algo"] == algo and printed["episodes"] == 2
    assert {"config", "algo", "episodes", "summary", "timing"} <= set(res)
    assert res["algo"] == algo
    assert res["config"]["world"]["grid"] == GRID and res["config"]["world"]["ticks"] == TICKS
    assert res["config"]["metrics"]["interval"] == INTERVAL
    assert res["config"]["drones"]["count"] == (0 if algo == "none" else DRONES)
    n_int = -(-TICKS // INTERVAL)
    assert len(res["episodes"]) == 2
    for k, ep in enumerate(res["episodes"]):
        assert EPISODE_KEYS <= set(ep)
        assert ep["seed"] == episode_seed(SEED, k)
        assert ep["ticks"] == TICKS
        assert len(ep["burned_per_interval"]) == n_int and len(ep["payload_per_interval"]) == n_int
        assert all(isinstance(v, int) and v >= 0 for v in ep["burned_per_interval"] + ep["payload_per_interval"])
        assert ep["burned_total"] == sum(ep["burned_per_interval"]) > 0
        assert ep["success"] == (ep["burned_total"] < 200)
        assert len(ep["seen_fraction"]) == TICKS
        sf = np.array(ep["seen_fraction"])
        assert np.all((sf >= 0) & (sf <= 1)) and np.all(np.diff(sf) >= 0)
        if algo == "none":
            assert sum(ep["payload_per_interval"]) == 0 and sf.max() == 0
        else:
            assert sf[-1] > 0
    s = res["summary"]
    assert SUMMARY_KEYS <= set(s)
    burned = np.array([e["burned_per_interval"] for e in res["episodes"]], dtype=float)
    np.testing.assert_allclose(s["burned_per_interval_mean"], burned.mean(axis=0))
    np.testing.assert_allclose(s["burned_per_interval_std"], burned.std(axis=0))
    payload = np.array([e["payload_per_interval"] for e in res["episodes"]], dtype=float)
    np.testing.assert_allclose(s["payload_per_interval_mean"], payload.mean(axis=0))
    assert s["success_rate"] == pytest.approx(np.mean([e["success"] for e in res["episodes"]]))
    assert set(res["timing"]) >= {"ticks_per_s"} and res["timing"]["ticks_per_s"] > 0

    # final.npz: names, dtypes, shapes; the same arrays as an in-process run of the same config
    assert {"state", "rho_fire", "rho_cov", "seen", "elevation", "vegetation", "drone_xy"} <= set(npz.files)
    assert npz["state"].dtype == np.uint8 and npz["state"].shape == (GRID, GRID)
    assert npz["rho_fire"].dtype == np.float32 and npz["rho_cov"].dtype == np.float32
    assert npz["rho_fire"].shape == npz["rho_cov"].shape == (GRID, GRID)
    assert npz["seen"].dtype == bool and npz["seen"].shape == (GRID, GRID)
    assert npz["elevation"].shape == npz["vegetation"].shape == (GRID, GRID)
    nd = 0 if algo == "none" else DRONES
    assert npz["drone_xy"].shape == (nd, 2) and np.issubdtype(npz["drone_xy"].dtype, np.integer)
    assert set(np.unique(npz["state"]).tolist()) <= {0, 1, 2, 3}

    cfg = config_for_algo(load(scenario, {"world": {"grid": GRID, "ticks": TICKS, "seed": SEED},
                                          "drones": {"count": DRONES}}), algo)
    again, final = run(cfg, algo, make_policy(algo, cfg), 2, SEED)
    assert again["episodes"] == res["episodes"]
    np.testing.assert_array_equal(npz["state"], final.cells)
    np.testing.assert_array_equal(npz["seen"], final.seen)
    np.testing.assert_array_equal(npz["rho_fire"], final.rho_fire)
    np.testing.assert_array_equal(npz["vegetation"], final.static.vegetation)
    # drone_xy columns are (x, y)
    np.testing.assert_array_equal(npz["drone_xy"][:, 0], final.x)
    np.testing.assert_array_equal(npz["drone_xy"][:, 1], final.y)
    if nd:
        assert not np.array_equal(final.x, final.y)  # the column test is not vacuous


def test_sim_config_error_exits_2_naming_the_key(tmp_path, capsys):
    rc = main(["sim", "--algo", "none", "--grid", "-4", "--out", str(tmp_path / "r.json"), "--quiet"])
    assert rc == 2
    assert "world.grid" in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text("[fire]\nhumidity_pct = 150\n")
    rc = main(["sim", "--config", str(bad), "--out", str(tmp_path / "r.json"), "--quiet"])
    assert rc == 2 and "fire.humidity_pct" in capsys.readouterr().err


def test_sim_rejects_zero_episodes(tmp_path, capsys):
    assert main(["sim", "--episodes", "0", "--out", str(tmp_path / "r.json"), "--quiet"]) == 2


def test_sim_subprocess_end_to_end(tmp_path, scenario):
    out = tmp_path / "results.json"
    cmd = [sys.executable, "-m", "emberswarm.cli", "sim", "--algo", "heuristic", "--episodes", "1", "--ticks", "40",
           "--grid", str(GRID), "--drones", "4", "--seed", "1", "--config", str(scenario), "--out", str(out),
           "--quiet"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    assert res["algo"] == "heuristic" and res["episodes"][0]["ticks"] == 40
    assert res["episodes"][0]["seed"] == episode_seed(1, 0)
    assert json.loads(proc.stdout.strip().splitlines()[-1])["out"] == str(out)
