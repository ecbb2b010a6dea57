"""`emberswarm run` records the whole mission to DIR/mission.mcap by default."""

import json
import subprocess
import sys
from collections import Counter

import pytest
from mcap.reader import make_reader


@pytest.mark.slow
def test_run_records_every_tick_of_every_drone(tmp_path):
    ticks, drones = 30, 4
    cmd = [sys.executable, "-m", "emberswarm.cli", "run", "--algo", "heuristic", "--drones", str(drones),
           "--ticks", str(ticks), "--grid", "40", "--seed", "2", "--out", str(tmp_path), "--quiet",
           "--timeout", "120"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    counts = Counter()
    with (tmp_path / "mission.mcap").open("rb") as f:
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] += 1
    downs = {t: n for t, n in counts.items() if t.endswith("/down")}
    assert len(downs) == drones
    assert set(downs.values()) == {ticks}  # one observation per drone and tick, none missing
    assert counts["/drones"] == ticks
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["episodes"][0]["ticks"] == ticks


@pytest.mark.slow
def test_no_record_skips_the_file(tmp_path):
    cmd = [sys.executable, "-m", "emberswarm.cli", "run", "--algo", "levy", "--drones", "2", "--ticks", "10",
           "--grid", "40", "--out", str(tmp_path), "--quiet", "--no-record", "--timeout", "120"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert not (tmp_path / "mission.mcap").exists()
    assert (tmp_path / "summary.json").exists()
