"""Over Zenoh on loopback: `record`, `record --recover` after SIGKILL, `view --save`, `view --web`."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from mcap.reader import make_reader

from protocol import keys
from protocol.session import free_port, loopback_endpoint, open_session
from recording.synthetic import mission_frames, publish, wait_matching

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
MISSION = "live-test"


@pytest.fixture
def procs():
    started: list[subprocess.Popen] = []
    yield started
    for p in started:
        if p.poll() is None:
            p.kill()
        p.wait(timeout=10)


@pytest.fixture
def pub_session():
    ep = loopback_endpoint(free_port())
    s = open_session("peer", listen=[ep])
    try:
        yield s, ep
    finally:
        s.close()


def cli(procs, *args) -> subprocess.Popen:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    p = subprocess.Popen([sys.executable, "-m", "emberswarm.cli", *args], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    procs.append(p)
    return p


def channel_data(path: Path) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = {}
    with open(path, "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages(log_time_order=False):
            if ch.topic.startswith("ember/"):
                out.setdefault(ch.topic, []).append(m.data)
    return out


def test_record_counts_every_message(procs, pub_session, tmp_path):
    s, ep = pub_session
    out = tmp_path / "rec.mcap"
    p = cli(procs, "record", "--mission", MISSION, "--connect", ep, "--out", str(out), "--stop-at-end",
            "--duration", "60")
    assert wait_matching(s, keys.world_tick(MISSION), 30), p.stderr.read() if p.poll() is not None else "no sub"
    frames = list(mission_frames(MISSION, drones=4, ticks=20, grid=24, snapshot_every=5))
    publish(s, frames, hz=40)
    assert p.wait(timeout=60) == 0, p.stderr.read()
    got = channel_data(out)
    want: dict[str, list[bytes]] = {}
    for k, d in frames:
        want.setdefault(k, []).append(d)
    assert {k: len(v) for k, v in got.items()} == {k: len(v) for k, v in want.items()}
    assert got == want


def test_sigkill_then_recover(procs, pub_session, tmp_path):
    s, ep = pub_session
    out = tmp_path / "killed.mcap"
    p = cli(procs, "record", "--mission", MISSION, "--connect", ep, "--out", str(out), "--duration", "60")
    assert wait_matching(s, keys.world_tick(MISSION), 30)
    frames = list(mission_frames(MISSION, drones=4, ticks=400, grid=16, snapshot_every=20))
    sent: list[tuple[str, bytes, float]] = []
    pubs: dict = {}
    t0 = time.monotonic()
    kill_at = t0 + 3.0
    for k, d in frames:
        if k.endswith("/world/tick"):
            time.sleep(0.01)  # ~60-100 ticks/s
        publish(s, [(k, d)], publishers=pubs)
        sent.append((k, d, time.monotonic()))
        if time.monotonic() >= kill_at:
            break
    p.send_signal(signal.SIGKILL)
    killed = time.monotonic()
    p.wait(timeout=10)
    fixed = tmp_path / "fixed.mcap"
    r = subprocess.run([sys.executable, "-m", "emberswarm.cli", "record", "--recover", str(out),
                        "--out", str(fixed)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    got = channel_data(fixed)  # the seeking reader: a valid, finished file
    must: dict[str, list[bytes]] = {}
    for k, d, t in sent:
        if t <= killed - 1.0:
            must.setdefault(k, []).append(d)
    assert sum(len(v) for v in must.values()) > 100
    for k, v in must.items():
        assert got.get(k, [])[:len(v)] == v, k
    assert sum(len(v) for v in got.values()) <= len(sent)


def test_view_save_over_zenoh(procs, pub_session, tmp_path):
    from test_recording_rerun import check_views

    s, ep = pub_session
    out = tmp_path / "live.rrd"
    p = cli(procs, "view", "--mission", MISSION, "--connect", ep, "--save", str(out), "--until-end", "--duration", "60")
    assert wait_matching(s, keys.world_tick(MISSION), 30)
    frames = list(mission_frames(MISSION, drones=3, ticks=12, grid=24, snapshot_every=4))
    publish(s, frames, hz=40)
    assert p.wait(timeout=60) == 0, p.stderr.read()
    check_views(out, ticks=12, snapshots=4)


def _get(url: str) -> int:
    with urllib.request.urlopen(url, timeout=2) as r:
        return r.status


def test_view_web_answers_and_stops(procs, pub_session):
    s, ep = pub_session
    web, grpc = free_port(), free_port()
    p = cli(procs, "view", "--mission", MISSION, "--connect", ep, "--web", "--port", str(web), "--grpc-port",
            str(grpc), "--duration", "60")
    deadline = time.monotonic() + 40
    status = None
    while time.monotonic() < deadline and status is None:
        try:
            status = _get(f"http://127.0.0.1:{web}/")
        except OSError:
            assert p.poll() is None, p.stderr.read()
            time.sleep(0.2)
    assert status == 200
    publish(s, list(mission_frames(MISSION, drones=2, ticks=5, grid=16)), hz=50)
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=30) == 0, p.stderr.read()
    time.sleep(0.5)
    for port in (web, grpc):
        with pytest.raises(OSError):
            _get(f"http://127.0.0.1:{port}/")


def test_the_web_viewer_server_dies_with_a_sigkilled_viewer(tmp_path, reaper, survivors):
    """The `rerun --serve-web` child follows its viewer even when the viewer cannot clean up (SIGKILL):
    nothing of `view` (or of `run --view`) is left listening."""
    port, grpc = free_port(), free_port()
    script = ("import sys, time\nfrom recording.live import RerunOutput\n"
              f"out = RerunOutput(web=True, port={port}, grpc_port={grpc}).__enter__()\n"
              "print(out.proc.pid, flush=True)\ntime.sleep(600)\n")
    viewer = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              text=True, cwd=ROOT, process_group=0)
    reaper.add(viewer.pid)
    server = int(viewer.stdout.readline())
    reaper.add(server)
    os.kill(server, 0)  # it is up
    viewer.kill()
    viewer.wait(10)
    assert not survivors({"rerun server": server}, 10), f"rerun server {server} outlived its viewer"


@pytest.mark.slow
def test_run_view_prints_the_url_that_opens_the_stream_and_the_view_starts_with_the_first_tick(tmp_path):
    """`run --view` waits for its viewer before the drones join (the view holds every tick, the first one
    too) and prints the page that opens the live stream, not Rerun's welcome screen. What that page loads
    is read back over the viewer's gRPC: Rerun's own `rerun --save` connects to the printed stream URL and
    writes what it receives, which holds the mission's entities."""
    from urllib.parse import parse_qs, urlparse

    from rerun.chunk import RrdReader

    from recording import web_url

    ticks = 60
    run = subprocess.Popen([sys.executable, "-m", "emberswarm.cli", "run", "--algo", "heuristic", "--drones", "2",
                            "--ticks", str(ticks), "--grid", "40", "--sync", "realtime", "--hz", "20", "--view",
                            "--no-record", "--out", str(tmp_path), "--quiet", "--timeout", "180"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, process_group=0)
    saver = None
    try:
        printed = None
        deadline = time.monotonic() + 120
        while printed is None and time.monotonic() < deadline:
            line = run.stderr.readline()
            if not line:
                break
            if "Rerun web viewer on " in line:
                printed = line.split("Rerun web viewer on ", 1)[1].strip()
        assert printed == web_url(), printed
        stream = parse_qs(urlparse(printed).query)["url"][0]
        assert stream == "rerun+http://127.0.0.1:9876/proxy"
        saved = tmp_path / "page.rrd"
        saver = subprocess.run([str(Path(sys.executable).with_name("rerun")), "--bind", "127.0.0.1", "--port",
                                str(free_port()), "--save", str(saved), stream],
                               capture_output=True, text=True, timeout=120)
        assert saver.returncode == 0, saver.stderr[-2000:]
        _, err = run.communicate(timeout=120)
        assert run.returncode == 0, err[-3000:]
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait(10)
    drone_ticks: set[int] = set()
    entities: set[str] = set()
    for ch in RrdReader(saved).stream().to_chunks():
        entities.add(ch.entity_path)
        rb = ch.to_record_batch()
        if ch.entity_path == "/world/drones" and "tick" in rb.schema.names:
            drone_ticks.update(t for t in rb.column("tick").to_pylist() if t is not None)
    assert {"/world/fire", "/world/rho_fire", "/world/rho_cov", "/world/drones", "/metrics/burned"} <= entities
    assert drone_ticks == set(range(ticks)), sorted(set(range(ticks)) - drone_ticks)[:10]
    log = (tmp_path / "logs" / "viewer.log").read_text()
    stats = json.loads([ln for ln in log.splitlines() if ln.startswith("{")][-1])
    assert stats["last_tick"] == ticks and stats["ticks"] >= ticks, stats
    assert 0 <= stats["lag_ms"]["p50"] <= stats["lag_ms"]["p99"] <= stats["lag_ms"]["max"]  # how far behind


def test_the_last_ticks_drones_are_logged_when_the_mission_ends_not_only_at_close(tmp_path):
    """At close, a live web viewer's server may stop before it passed the last chunks on (the view then
    lacked the last tick under load): the sink logs the last tick's drones as soon as the end is seen."""
    from recording.live import RerunOutput
    from recording.rerun_sink import RerunSink

    ticks = 6
    with RerunOutput(save=tmp_path / "v.rrd") as out:
        sink = RerunSink(out.rec)
        for key, payload in mission_frames("m", drones=3, ticks=ticks, grid=24):
            sink.handle(key, payload, time.time_ns())
        assert sink.end_seen and sink.logged_ticks == ticks  # before close
        sink.close()
        assert sink.logged_ticks == ticks  # close logs nothing twice
