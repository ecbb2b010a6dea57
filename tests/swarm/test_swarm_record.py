"""`emberswarm run` records the whole mission to DIR/mission.mcap by default."""

import json
import subprocess
import sys
from collections import Counter

import numpy as np
import pytest
from mcap.reader import make_reader

from agent.heuristic import HeuristicPolicy
from core import config as config_mod
from core.counter_rng import episode_seed
from protocol import constants as C
from protocol.codec import Decoder
from world.episode import run_episode


@pytest.mark.slow
def test_run_records_every_tick_of_every_drone(tmp_path):
    ticks, drones = 30, 4
    cmd = [sys.executable, "-m", "emberswarm.cli", "run", "--algo", "heuristic", "--drones", str(drones),
           "--ticks", str(ticks), "--grid", "40", "--seed", "2", "--out", str(tmp_path), "--quiet",
           "--timeout", "120", "--record-view-max-px", "16"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    counts = Counter()
    fire_widths = set()
    first: dict[str, int] = {}
    with (tmp_path / "mission.mcap").open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] += 1
            first.setdefault(channel.topic, message.log_time)
            if channel.topic == "/world/fire":
                from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

                fire_widths.add(RawImage.FromString(message.data).width)
    assert fire_widths == {14}  # --record-view-max-px reached the recorder: 40 cells, 3 x 3 per pixel
    downs = {t: n for t, n in counts.items() if t.endswith("/down")}
    assert len(downs) == drones
    assert set(downs.values()) == {ticks}  # one observation per drone and tick, none missing
    assert counts["/drones"] == ticks
    # the image camera's frames come with the world's config, before the first drone cloud needs them
    assert first["/tf"] <= first["/drones"] and first["/world/camera"] <= first["/drones"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["episodes"][0]["ticks"] == ticks


@pytest.mark.slow
def test_the_world_sends_every_drop_and_every_start_of_a_detection_on_world_events(tmp_path):
    ticks, drones, scenario = 80, 4, "tests/emberswarm/tiny_experiment.toml"
    cmd = [sys.executable, "-m", "emberswarm.cli", "run", "--algo", "heuristic", "--config", scenario, "--drones",
           str(drones), "--ticks", str(ticks), "--grid", "40", "--seed", "2", "--out", str(tmp_path), "--quiet",
           "--timeout", "120", "--record-view-max-px", "16"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    sent = Counter()
    dec = Decoder()
    with (tmp_path / "mission.mcap").open("rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=["ember/run/world/events"]):
            msg = dec.decode(message.data)
            sent[(msg.get_type(), msg.get_srcSystem())] += 1
    # what the same mission does in-process (`run` equals `sim` bit for bit): drops, and ticks in which a
    # drone sees fire after a tick without
    cfg = config_mod.load(scenario, {"world": {"ticks": ticks, "grid": 40, "seed": 2}, "drones": {"count": drones}})
    want = Counter()
    before = np.zeros(drones, dtype=bool)

    def count(state, events):
        nonlocal before
        for i in np.flatnonzero(events.dropped):
            want[("EMBER_PAYLOAD_DROP", int(i) + 1)] += 1
        for i in np.flatnonzero(events.detected & ~before):
            want[("EMBER_FIRE_DETECTION", int(i) + 1)] += 1
        before = events.detected.copy()

    run_episode(cfg, HeuristicPolicy(cfg), episode_seed(2, 0), on_tick=count)
    assert sum(v for (k, _), v in want.items() if k == "EMBER_PAYLOAD_DROP") > 0  # the case has drops
    assert sent == want


@pytest.mark.slow
def test_no_record_skips_the_file(tmp_path):
    cmd = [sys.executable, "-m", "emberswarm.cli", "run", "--algo", "levy", "--drones", "2", "--ticks", "10",
           "--grid", "40", "--out", str(tmp_path), "--quiet", "--no-record", "--timeout", "120"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert not (tmp_path / "mission.mcap").exists()
    assert (tmp_path / "summary.json").exists()


def _nice(pid: int, tid: int | None = None) -> int:
    """The nice value of a process (or of one of its threads), from /proc/.../stat (field 19)."""
    from pathlib import Path

    stat = Path(f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat").read_text()
    return int(stat[stat.rindex(")") + 2:].split()[16])


def _thread_nices(pid: int) -> dict[int, int]:
    """{thread id: nice} of every thread of a process."""
    import os

    return {int(t): _nice(pid, int(t)) for t in os.listdir(f"/proc/{pid}/task")}


def _bench_distributed(flag: str) -> dict:
    """`bench distributed FLAG` of 2 pairs of small missions (4 drones, 20 ticks, 2 a process): its one layout's row."""
    cmd = [sys.executable, "-m", "emberswarm.cli", "bench", "distributed", flag, "--drones", "4", "--ticks", "20",
           "--grid", "40", "--layouts", "2", "--repeats", "2"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)["layouts"][0]


@pytest.mark.slow
def test_bench_distributed_record_measures_with_and_without_in_one_run():
    row = _bench_distributed("--record")
    cost = row["record_cost"]
    assert len(cost["ticks_per_s_without"]) == len(cost["ticks_per_s_with"]) == len(cost["drop_pct"]) == 2
    assert row["ticks_per_s"] in cost["ticks_per_s_with"]
    # 4 drones x 20 ticks of observations and actions at least, every one written
    assert row["recorder"]["messages"] >= 2 * 4 * 20 and row["recorder"]["dropped"] == 0


@pytest.mark.slow
def test_bench_distributed_envelope_pairs_signed_missions_with_and_without_it():
    cost = _bench_distributed("--envelope")["envelope_cost"]
    assert len(cost["ticks_per_s_without"]) == len(cost["ticks_per_s_with"]) == len(cost["drop_pct"]) == 2
    assert cost["payloads_signed_without"] == [False, False] and cost["payloads_signed_with"] == [True, True]
    assert 0 < cost["world_seal_ms_per_tick"] < cost["tick_ms_without_median"]


@pytest.mark.slow
def test_children_of_a_sigkilled_run_stop_too(tmp_path, reaper, survivors):
    """Even a supervisor killed with SIGKILL leaves nothing behind: every child follows its parent."""
    import os
    import signal
    import time

    cmd = [sys.executable, "-m", "emberswarm.cli", "run", "--algo", "heuristic", "--drones", "2", "--ticks", "100000",
           "--grid", "40", "--sync", "realtime", "--hz", "5", "--out", str(tmp_path), "--quiet",
           "--record-sched", "idle"]
    run = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, process_group=0)
    pids_file = tmp_path / "logs" / "pids.json"
    pids: dict = {}
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not {"world", "recorder", "agent-000", "agent-001"} <= set(pids):
            time.sleep(0.3)
            if pids_file.exists():
                pids = json.loads(pids_file.read_text())
        assert {"world", "recorder", "agent-000", "agent-001"} <= set(pids), pids
        # the recorder yields the CPU to the mission (run's RECORDER_NICE), every thread of it, Zenoh's
        # receivers too; the other processes keep the default
        base = _nice(os.getpid())
        threads = _thread_nices(pids["recorder"])
        assert len(threads) > 1 and set(threads.values()) == {19}, threads
        assert _nice(pids["world"]) == _nice(pids["agent-000"]) == base
        # ... and with --record-sched idle runs under SCHED_IDLE, so a waking mission thread preempts it at once
        policies = {tid: os.sched_getscheduler(tid) for tid in threads}
        assert set(policies.values()) == {os.SCHED_IDLE}, policies
        assert os.sched_getscheduler(pids["world"]) == os.sched_getscheduler(pids["agent-000"]) == os.SCHED_OTHER
        os.kill(run.pid, signal.SIGKILL)
        run.wait(10)
        alive = survivors(pids, 20)
        assert not alive, f"survived their parent: {alive}"
    finally:
        reaper.add(run.pid, *pids.values())


def _cmdline(pid: int) -> list[str]:
    try:
        return open(f"/proc/{pid}/cmdline", "rb").read().decode().split("\0")
    except OSError:
        return []


@pytest.mark.slow
def test_drone_processes_connect_to_the_recorder_directly_so_no_first_frame_is_lost(tmp_path):
    """A peer that met the recorder only through the world's gossip loses what it publishes before they
    meet (measured: 11 of 30 first puts); `run` gives the recorder its own endpoint and every drone
    process connects to it at start."""
    import time

    ticks, drones = 150, 4
    cmd = [sys.executable, "-m", "emberswarm.cli", "run", "--algo", "heuristic", "--drones", str(drones),
           "--drones-per-process", "2", "--ticks", str(ticks), "--grid", "40", "--seed", "3", "--sync", "realtime",
           "--hz", "40", "--out", str(tmp_path), "--quiet", "--timeout", "120", "--record-view-max-px", "16"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines: dict[str, list[str]] = {}
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(lines) < 3:
            try:
                pids = json.loads((tmp_path / "logs" / "pids.json").read_text())
            except (OSError, ValueError):
                pids = {}
            for name, pid in pids.items():
                if (name.startswith("agent-") or name == "recorder") and name not in lines:
                    argv = _cmdline(pid)
                    if argv and argv[:len(cmd)] != cmd:  # between fork and exec a child shows run's argv
                        lines[name] = argv
            time.sleep(0.05)
        _, err = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err[-2000:]
    rec = lines["recorder"]
    listen = rec[rec.index("--listen") + 1]
    agents = [argv for name, argv in lines.items() if name.startswith("agent-")]
    assert len(agents) == 2
    for argv in agents:
        connects = [argv[i + 1] for i, a in enumerate(argv) if a == "--connect"]
        assert listen in connects and len(connects) == 2  # the world's endpoint and the recorder's
    ups: dict[str, list[int]] = {}
    dec = Decoder()
    with (tmp_path / "mission.mcap").open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic.endswith("/up"):
                msg = dec.decode(message.data)
                if msg.get_msgId() == C.MSG_ACTION:
                    ups.setdefault(channel.topic, []).append(int(msg.tick))
    assert len(ups) == drones
    for topic, seen in ups.items():
        assert min(seen) == 0, topic  # the first action of every drone is in the recording
        assert len(seen) >= ticks - 2, topic  # realtime: an agent that runs late may skip a tick
