"""`emberswarm run --mavlink`: ground stations that we did not write (pymavlink's mavutil, MAVProxy,
MAVSDK-Python) see every drone and the world, their RTL is acknowledged and flown, and what they send wrong
changes nothing."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from pymavlink import mavutil

from core.config import Config
from nodes.bridge import geo_from_config
from protocol.gcs_services import PARAMS

TICKS, DRONES, GRID, SEED = 1500, 4, 60, 5
FLAGS = ["--algo", "heuristic", "--drones", str(DRONES), "--ticks", str(TICKS), "--grid", str(GRID), "--seed",
         str(SEED)]


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Gcs(threading.Thread):
    """A ground station on ``url`` (udpin:127.0.0.1:PORT, tcp:…): heartbeats per system, last positions, acks
    and texts."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="common",
                                               **({"retries": 0} if url.startswith("tcp:") else {}))
        self.heartbeats: dict[int, int] = {}
        self.types: set[str] = set()  # every message type it received (pymavlink's common dialect)
        self.modes: dict[int, set[str]] = {}  # every mode name each system's heartbeats showed (as MAVProxy names it)
        self.positions: dict[int, tuple[float, float]] = {}
        self.acks: list[tuple[int, int, int]] = []
        self.params: dict[int, dict[int, tuple[str, int]]] = {}  # system -> index -> (name, count)
        self.texts: list[tuple[int, str]] = []
        self.frames = 0  # every frame received (pymavlink counts the gaps in their sequence numbers: conn.mav_loss)
        self.stop = threading.Event()
        self.lock = threading.Lock()

    def run(self) -> None:
        while not self.stop.is_set():
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None:
                continue
            t, s = m.get_type(), m.get_srcSystem()
            with self.lock:
                self.frames += 1
                self.types.add(t)
                if t == "HEARTBEAT":
                    self.heartbeats[s] = self.heartbeats.get(s, 0) + 1
                    self.modes.setdefault(s, set()).add(mavutil.mode_string_v10(m))
                elif t == "GLOBAL_POSITION_INT":
                    self.positions[s] = (m.lat / 1e7, m.lon / 1e7)
                elif t == "COMMAND_ACK":
                    self.acks.append((s, m.command, m.result))
                elif t == "PARAM_VALUE":
                    self.params.setdefault(s, {})[m.param_index] = (m.param_id, m.param_count)
                elif t == "STATUSTEXT":
                    self.texts.append((s, m.text))

    def wait(self, pred, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if pred(self):
                    return
            time.sleep(0.05)
        raise AssertionError(f"the ground station did not see {what} within {timeout} s: {self.heartbeats}")

    def raw(self, data: bytes) -> None:
        self.conn.write(data)


@pytest.fixture
def gcs():
    g = Gcs(f"udpin:127.0.0.1:{_udp_port()}")
    g.start()
    try:
        yield g
    finally:
        g.stop.set()
        g.join(5)
        g.conn.close()


def _run(tmp_path, port: int, reaper, env: dict | None = None, mavlink: str = "udpout",
         flags: list[str] | None = None, rate: int = 5) -> subprocess.Popen:
    """`run --mavlink MAVLINK:127.0.0.1:PORT` of ``flags`` (default: FLAGS in lockstep) into ``tmp_path``."""
    flags = [*FLAGS, "--sync", "lockstep"] if flags is None else flags
    cmd = [sys.executable, "-m", "emberswarm.cli", "run", *flags, "--out", str(tmp_path),
           "--quiet", "--timeout", "240", "--mavlink", f"{mavlink}:127.0.0.1:{port}", "--mavlink-rate", str(rate)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, process_group=0,
                         env={**os.environ, **(env or {})})
    reaper.add(p.pid)
    return p


FAR_CELLS = 8


def _cells_apart(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Chebyshev distance in cells of two (lat, lon) positions, through the bridge's own map to cells."""
    geo = geo_from_config(Config().replace(world={"grid": GRID}, drones={"count": DRONES}).to_dict())
    (ax, ay), (bx, by) = geo.to_cell(*a), geo.to_cell(*b)
    return max(abs(ax - bx), abs(ay - by))


def _sim_final(tmp_path, commands: str | None) -> dict:
    out = tmp_path / "sim"
    cmd = [sys.executable, "-m", "emberswarm.cli", "sim", *FLAGS, "--out", str(out / "r.json"), "--save-state",
           str(out / "final.npz"), "--quiet", *(["--commands", commands] if commands else [])]
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    with np.load(out / "final.npz") as f:
        return {k: f[k] for k in f.files}


def _final(path) -> dict:
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


@pytest.mark.slow
def test_a_ground_station_sees_every_drone_flies_an_rtl_and_bad_input_changes_nothing(tmp_path, gcs, reaper):
    p = _run(tmp_path / "run", gcs.conn.port.getsockname()[1], reaper)
    want = set(range(1, DRONES + 1)) | {251}
    gcs.wait(lambda g: want <= set(g.heartbeats), 90, "a heartbeat of every drone and of the world")
    # what a ground station may send wrong: garbage, a truncated frame, a bad CRC, a command for nobody
    rtl = gcs.conn.mav.command_long_encode(3, 1, mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)
    good = rtl.pack(gcs.conn.mav)
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    for junk in (b"\x00" * 30, os.urandom(40).replace(b"\xfd", b"\x00"), good[:9], bad_crc):
        gcs.raw(junk)
    gcs.conn.mav.command_long_send(9, 1, mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)
    gcs.raw(good)
    gcs.wait(lambda g: any(a[0] == 3 for a in g.acks), 60, "the COMMAND_ACK of drone 3")
    # QGroundControl's first request at connect: drone 2's whole parameter list (issue 26's target: within 2 s;
    # the bound here leaves room for a loaded machine, the time is printed)
    gcs.conn.target_system, gcs.conn.target_component = 2, 1
    t0 = time.monotonic()
    gcs.conn.param_fetch_all()
    gcs.wait(lambda g: len(g.params.get(2, {})) == len(PARAMS), 10, "drone 2's parameters")
    print(f"\n[mavlink] {len(PARAMS)} parameters of drone 2 in {time.monotonic() - t0:.3f} s")
    assert {count for _, count in gcs.params[2].values()} == {len(PARAMS)}
    assert {name for name, _ in gcs.params[2].values()} == set(PARAMS)
    _, err = p.communicate(timeout=240)
    assert p.returncode == 0, err[-3000:]
    run = tmp_path / "run"
    summary = json.loads((run / "summary.json").read_text())
    assert gcs.acks == [(3, mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavutil.mavlink.MAV_RESULT_ACCEPTED)]
    commands = [json.loads(ln) for ln in (run / "commands.jsonl").read_text().splitlines()]
    assert [(c["drone"], c["command"]) for c in commands] == [(3, "rtl")] and 0 <= commands[0]["tick"] < TICKS
    assert summary["commands"] == commands
    bridge = summary["mavlink"]
    assert bridge["commands"] == {"forwarded": 1, "unknown_system": 1, "answered": 1}
    assert bridge["rejected"].get("bad_crc") == 1 and bridge["rejected"].get("truncated") == 1
    assert sum(bridge["rejected"].values()) == 4 and bridge["vehicles"] == DRONES
    # only the common dialect reaches a ground station: not the world's EMBER_FIRE_DETECTION / PAYLOAD_DROP
    assert not [t for t in gcs.types if t.startswith("UNKNOWN")], gcs.types
    # one run of sequence numbers per (system, component) across telemetry, events, answers and the world's ACKs:
    # pymavlink counts no frame lost (issue 45: 48-81 % before)
    assert gcs.conn.mav_loss == 0 and gcs.frames > 100 * DRONES, (gcs.conn.mav_loss, gcs.frames)
    # it listened to the drones only around its intervals: far fewer frames than the world sent
    assert 0 < bridge["observations_read"] < 0.6 * TICKS * DRONES, bridge
    # the ground station's last positions are where the drones ended, through the geo origin
    cfg = Config().replace(world={"grid": GRID}, drones={"count": DRONES})
    geo = geo_from_config(cfg.to_dict())
    final = _final(run / "final.npz")
    for d in range(1, DRONES + 1):
        assert geo.to_cell(*gcs.positions[d]) == pytest.approx(tuple(final["drone_xy"][d - 1]), abs=0.02)
    # the RTL is part of the mission: `sim --commands` flies the same world, and without it another one
    again = _sim_final(tmp_path, str(run / "commands.jsonl"))
    assert all(np.array_equal(final[k], again[k]) for k in final), "run != sim --commands"
    plain = _sim_final(tmp_path / "plain", None)
    assert not all(np.array_equal(final[k], plain[k]) for k in final)


def _tcp_gcs(port: int, timeout: float) -> Gcs:
    """A ground station connecting with pymavlink's own ``tcp:`` client, as soon as the bridge listens."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            g = Gcs(f"tcp:127.0.0.1:{port}")
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
            continue
        g.start()
        return g


@pytest.mark.slow
def test_over_tcp_a_ground_station_sees_every_drone_and_its_rtl_and_mode_rtl_are_flown(tmp_path, reaper):
    """`run --mavlink tcpin:…`: the commands come as a byte stream, in pieces and with noise between frames
    (issue 26: over TCP no command was acknowledged); each is cut out, acknowledged and flown.  The drones
    read as ArduCopter's modes, so pymavlink's `set_mode("RTL")` (MAVProxy's `mode RTL`) returns one."""
    port = _tcp_port()
    # 20 Hz and drone 2 commanded only once it is far from the base: its flight home then lasts longer than one
    # of the bridge's intervals, so a heartbeat shows the RTL (near the base it could end between two)
    p = _run(tmp_path / "run", port, reaper, mavlink="tcpin", rate=20)
    gcs = _tcp_gcs(port, 90)
    try:
        gcs.wait(lambda g: set(range(1, DRONES + 1)) | {251} <= set(g.heartbeats) and 2 in g.positions, 90,
                 "every drone and the world")
        start = gcs.positions[2]
        rtl = gcs.conn.mav.command_long_encode(3, 1, mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0,
                                               0, 0).pack(gcs.conn.mav)
        nobody = gcs.conn.mav.command_long_encode(9, 1, mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0,
                                                  0, 0, 0).pack(gcs.conn.mav)
        stream = b"\x55" * 7 + nobody + rtl  # noise, then two frames back to back, written 5 bytes at a time
        for i in range(0, len(stream), 5):
            gcs.raw(stream[i:i + 5])
            time.sleep(0.01)
        gcs.wait(lambda g: any(a[0] == 3 for a in g.acks), 60, "the COMMAND_ACK of drone 3")
        gcs.wait(lambda g: _cells_apart(g.positions[2], start) >= FAR_CELLS, 60, f"drone 2 {FAR_CELLS} cells out")
        gcs.conn.target_system = 2
        gcs.conn.set_mode("RTL")  # what MAVProxy's `mode RTL` sends: ArduCopter's mode number, by name
        gcs.wait(lambda g: any(a[0] == 2 for a in g.acks), 60, "the COMMAND_ACK of drone 2")
        gcs.wait(lambda g: "RTL" in g.modes.get(2, ()), 60, "drone 2 in RTL")
        _, err = p.communicate(timeout=240)
    finally:
        gcs.stop.set()
        gcs.join(5)
        gcs.conn.close()
    assert p.returncode == 0, err[-3000:]
    run = tmp_path / "run"
    accepted = mavutil.mavlink.MAV_RESULT_ACCEPTED
    assert gcs.acks == [(3, mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, accepted),
                        (2, mavutil.mavlink.MAV_CMD_DO_SET_MODE, accepted)]
    # drone 2's RTL was waited for above; drone 3's came early, near the base, and may end between two of the
    # bridge's intervals (5 Hz, the world ticking far faster): that it was flown is the summary and sim below
    assert {"AUTO", "RTL"} <= gcs.modes[2] and "AUTO" in gcs.modes[3]
    assert not gcs.modes[251] & {"AUTO", "RTL"}  # the world is no vehicle
    assert gcs.conn.mav_loss == 0 and gcs.frames > 100 * DRONES, (gcs.conn.mav_loss, gcs.frames)
    summary = json.loads((run / "summary.json").read_text())
    assert [(c["drone"], c["command"]) for c in summary["commands"]] == [(3, "rtl"), (2, "return")]
    assert summary["mavlink"]["commands"] == {"forwarded": 2, "unknown_system": 1}
    assert summary["mavlink"]["rejected"] == {"bad_magic": 1}
    again = _sim_final(tmp_path, str(run / "commands.jsonl"))
    final = _final(run / "final.npz")
    assert all(np.array_equal(final[k], again[k]) for k in final), "run != sim --commands"


@pytest.mark.slow
def test_a_restarted_agents_drone_reappears_in_the_ground_station(tmp_path, gcs, reaper):
    """`run --restart-agents --mavlink`: SIGKILL one drone's agent process; the ground station hears that
    drone say it was lost and go quiet, then say it rejoined and send heartbeats again."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "emberswarm.cli", "run", "--algo", "heuristic", "--drones", str(DRONES), "--ticks",
           "400", "--grid", str(GRID), "--seed", str(SEED), "--sync", "realtime", "--hz", "20",
           "--drones-per-process", "1", "--restart-agents", "--no-record", "--out", str(out), "--quiet",
           "--timeout", "240", "--mavlink", f"udpout:127.0.0.1:{gcs.conn.port.getsockname()[1]}",
           "--mavlink-rate", "5"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, process_group=0)
    reaper.add(p.pid)
    gcs.wait(lambda g: set(range(1, DRONES + 1)) | {251} <= set(g.heartbeats), 90, "every drone and the world")
    pids = json.loads((out / "logs" / "pids.json").read_text())
    os.kill(pids["agent-001"], signal.SIGKILL)

    def said(g, text: str) -> list[int]:
        return [s for s, t in g.texts if 1 <= s <= DRONES and t.startswith(text)]

    gcs.wait(lambda g: said(g, "lost"), 60, "a drone's 'lost' text")
    with gcs.lock:
        (victim,) = said(gcs, "lost")
        beats_when_lost = gcs.heartbeats[victim]
    gcs.wait(lambda g: said(g, "rejoined"), 90, f"drone {victim} rejoin")
    gcs.wait(lambda g: g.heartbeats[victim] >= beats_when_lost + 3, 30, f"drone {victim}'s heartbeats again")
    _, err = p.communicate(timeout=240)
    assert p.returncode == 0, err[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["rejoins"] == 1 and summary["lost_drones"] == [victim]
    assert summary["mavlink"]["vehicles"] == DRONES


@pytest.mark.slow
def test_a_signed_mission_rejects_an_unsigned_command(tmp_path, gcs, reaper):
    p = _run(tmp_path / "run", gcs.conn.port.getsockname()[1], reaper, env={"EMBERSWARM_SIGNING_KEY": "ab" * 32})
    gcs.wait(lambda g: {1, 2, 251} <= set(g.heartbeats), 90, "heartbeats of drones 1, 2 and the world")
    gcs.conn.mav.command_long_send(2, 1, mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)
    _, err = p.communicate(timeout=240)
    assert p.returncode == 0, err[-3000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["mavlink"]["rejected"] == {"unsigned": 1} and summary["commands"] == []
    assert gcs.acks == []
    final = _final(tmp_path / "run" / "final.npz")
    plain = _sim_final(tmp_path, None)
    assert all(np.array_equal(final[k], plain[k]) for k in final)


def test_bench_mavlink_intervals_count_the_streams_per_drone_and_the_worlds_heartbeat():
    from emberswarm.bench.mavlink import intervals
    from protocol.gcs import TELEMETRY

    rows = intervals(repeats=1)
    assert [r["drones"] for r in rows] == [50, 250]
    for r in rows:
        # every stream of every drone (the bench's interval sends all: HOME_POSITION too); the world's HEARTBEAT
        assert r["frames_per_interval"] == len(TELEMETRY) * r["drones"] + 1 and r["cpu_ms_per_interval"] > 0
    assert rows[1]["bytes_per_interval"] > 4 * rows[0]["bytes_per_interval"]


@pytest.mark.slow
def test_a_flood_on_the_bridges_port_is_counted_and_changes_nothing(tmp_path, gcs, reaper):
    """10k frames/s for 5 s of garbage and bad-CRC frames at the bridge: it keeps bridging, counts what it
    read by reason, and the world is the one `sim` flies (no command came through)."""
    p = _run(tmp_path / "run", gcs.conn.port.getsockname()[1], reaper)
    gcs.wait(lambda g: {1, 251} <= set(g.heartbeats), 90, "heartbeats of drone 1 and the world")
    rtl = gcs.conn.mav.command_long_encode(2, 1, mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)
    bad_crc = bytearray(rtl.pack(gcs.conn.mav))
    bad_crc[-1] ^= 0xFF
    junk = [bytes(bad_crc), b"\x55" * 40]
    with gcs.lock:
        heartbeats_before = sum(gcs.heartbeats.values())
    sent, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < 5.0:  # bounded: 5 s at about 10k frames/s
        for _ in range(100):
            gcs.raw(junk[sent % 2])
            sent += 1
        time.sleep(max(0.0, t0 + sent / 10_000 - time.monotonic()))
    with gcs.lock:  # the mission (1500 lockstep ticks) was flying when the flood began: telemetry went on
        heartbeats_during = sum(gcs.heartbeats.values())
    _, err = p.communicate(timeout=240)
    assert p.returncode == 0, err[-3000:]
    bridge = json.loads((tmp_path / "run" / "summary.json").read_text())["mavlink"]
    rejected = bridge["rejected"]
    assert set(rejected) == {"bad_crc", "bad_magic"} and 0 < sum(rejected.values()) <= sent
    assert bridge["commands"] == {} and heartbeats_during > heartbeats_before  # still bridging while flooded
    print(f"\n[mavlink] flood: {sent} frames in 5 s, {sum(rejected.values())} read and rejected: {rejected}")
    final = _final(tmp_path / "run" / "final.npz")
    plain = _sim_final(tmp_path, None)
    assert all(np.array_equal(final[k], plain[k]) for k in final)


# ------------------------------------------------------------------ real ground-station programs (issue 26, item 5)
# MAVProxy and MAVSDK-Python (with its mavsdk_server), pinned in constraints.txt and installed by `make venv`,
# each against `run --mavlink` over UDP and over TCP.  The mission runs in real time, as a user's would.
REALTIME = ["--algo", "heuristic", "--drones", str(DRONES), "--ticks", "3000", "--grid", str(GRID), "--seed",
            str(SEED), "--sync", "realtime", "--hz", "20", "--drones-per-process", "2", "--no-record"]
GEO = geo_from_config(Config().replace(world={"grid": GRID}, drones={"count": DRONES}).to_dict())
RTL_FROM = 8  # cells from the base a drone must have flown before the test returns it (so its return shows)
HOLD_POSITIONS = 10  # positions MAVSDK reports of a held drone (at the bridge's 5 Hz, 2 s): all the same


def _stop_mission(p: subprocess.Popen) -> None:
    """Ctrl-C, as a user ends a mission: `run` stops every process it started."""
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)
    p.communicate(timeout=60)


def _bridge_up(transport: str, port: int, timeout: float = 120) -> None:
    """Wait until the bridge sends (UDP: a datagram arrives on ``port``) or listens (TCP: a connect succeeds), so
    that a client starts against a flying swarm, as when one connects to a vehicle in the air."""
    deadline = time.monotonic() + timeout
    kind = socket.SOCK_DGRAM if transport == "udp" else socket.SOCK_STREAM
    while time.monotonic() < deadline:
        with socket.socket(socket.AF_INET, kind) as s:
            s.settimeout(1.0)
            try:
                if transport == "udp":
                    s.bind(("127.0.0.1", port))
                    s.recv(4096)
                else:
                    s.connect(("127.0.0.1", port))
                return
            except (TimeoutError, ConnectionRefusedError):
                time.sleep(0.2)
    raise AssertionError(f"the bridge did not come up on {transport} port {port} within {timeout} s")


def _from_base(position: tuple[float, float]) -> float:
    """Cells (Chebyshev: the drones' Moore moves) from the base cell, of a (lat, lon)."""
    x, y = GEO.to_cell(*position)
    return max(abs(x - GEO.base_x), abs(y - GEO.base_y))


def _wait_far(watch: Gcs, system: int) -> float:
    watch.wait(lambda g: system in g.positions and _from_base(g.positions[system]) >= RTL_FROM, 90,
               f"drone {system} {RTL_FROM} cells from the base")
    with watch.lock:
        return _from_base(watch.positions[system])


# MAVProxy's `link`: "link 1 OK (1234 packets, 5678 bytes, 0.00s delay, 0 lost, 0.0% loss, rate:...)"
LINK_LINE = re.compile(r"link \S+ OK \((?P<packets>\d+) packets, .*?(?P<lost>\d+) lost, (?P<loss>[\d.]+)% loss")


class MavProxy:
    """MAVProxy's console on a pipe: the lines it printed, and commands typed into it."""

    def __init__(self, master: str, out: str, state_dir, reaper) -> None:
        exe = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
        assert os.path.exists(exe), "MAVProxy is not installed: run `make venv` (constraints.txt pins it)"
        self.p = subprocess.Popen([sys.executable, exe, f"--master={master}", f"--out={out}", "--nowait",
                                   f"--state-basedir={state_dir}"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, bufsize=1, process_group=0)
        reaper.add(self.p.pid)
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.p.stdout:
            self.lines.append(line.rstrip())

    def type(self, command: str) -> None:
        self.p.stdin.write(command + "\n")
        self.p.stdin.flush()

    def wait(self, pred, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred(list(self.lines)):
                return
            time.sleep(0.1)
        raise AssertionError(f"MAVProxy did not show {what} within {timeout} s; its console:\n" +
                             "\n".join(self.lines[-40:]))

    def close(self) -> None:
        self.p.kill()  # MAVProxy ignores SIGTERM while its input thread waits
        self.p.wait(10)


@pytest.mark.slow
@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_mavproxy_detects_every_drone_and_its_mode_rtl_brings_one_home(tmp_path, reaper, transport):
    """MAVProxy 1.8.75 as the ground station: every drone detected, `mode RTL` on drone 3 → ACCEPTED and its
    distance to the base falls; its parameters download; no request of MAVProxy's goes unanswered (it prints
    "timed out" for those) and no "fence breach"."""
    port = _udp_port() if transport == "udp" else _tcp_port()
    mission = _run(tmp_path / "run", port, reaper, mavlink="udpout" if transport == "udp" else "tcpin",
                   flags=REALTIME)
    watch = Gcs(f"udpin:127.0.0.1:{_udp_port()}")  # what MAVProxy forwards (--out), as a second screen would show
    watch.start()
    mpx = None
    try:
        _bridge_up(transport, port)
        master = f"udpin:127.0.0.1:{port}" if transport == "udp" else f"tcp:127.0.0.1:{port}"
        mpx = MavProxy(master, f"udpout:127.0.0.1:{watch.conn.port.getsockname()[1]}", tmp_path / "mpx", reaper)
        detected = [f"Detected vehicle {d}:1 on link 0" for d in range(1, DRONES + 1)]
        mpx.wait(lambda lines: all(d in "\n".join(lines) for d in detected), 90, "every drone detected")
        far = _wait_far(watch, 3)
        mpx.type("vehicle 3")
        mpx.wait(lambda lines: "Set vehicle 3 (link 1)" in " ".join(lines), 30, "vehicle 3 selected")
        mpx.type("mode RTL")
        watch.wait(lambda g: (3, mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_RESULT_ACCEPTED) in g.acks,
                   30, "drone 3's ACCEPTED DO_SET_MODE")
        watch.wait(lambda g: _from_base(g.positions[3]) <= far - 3, 30, "drone 3 flying home")
        mpx.wait(lambda lines: "Got COMMAND_ACK: DO_SET_MODE: ACCEPTED" in "\n".join(lines), 10, "the ACK")
        received = f"Received {len(PARAMS)} parameters"  # once at connect, then once per fetch
        mpx.wait(lambda lines: received in "\n".join(lines), 30, "the parameters at connect")
        before = "\n".join(mpx.lines).count(received)
        mpx.type("param fetch")
        mpx.wait(lambda lines: "\n".join(lines).count(received) > before, 30, f"the {len(PARAMS)} parameters again")
        mpx.type("link")  # MAVProxy's link quality: the sequence gaps it counted since it connected
        mpx.wait(lambda lines: any(LINK_LINE.search(ln) for ln in lines), 10, "its link line")
    finally:
        if mpx is not None:
            mpx.close()
        watch.stop.set()
        watch.join(5)
        watch.conn.close()
        _stop_mission(mission)
    console = "\n".join(mpx.lines)
    assert "timed out" not in console and "fence breach" not in console, console
    link = next(m for m in map(LINK_LINE.search, mpx.lines) if m)
    assert int(link["packets"]) > 100 and (int(link["lost"]), float(link["loss"])) == (0, 0.0), link.group(0)
    assert "RTL" in watch.modes[3] and not [a for a in watch.acks if a[2] != mavutil.mavlink.MAV_RESULT_ACCEPTED]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert [(c["drone"], c["command"]) for c in summary["commands"]] == [(3, "return")]


@pytest.mark.slow
@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_mavsdk_attaches_to_a_drone_reads_its_position_and_returns_it(tmp_path, reaper, transport, caplog):
    """MAVSDK-Python 3.x: `System().connect()` attaches to a drone (not the world), `telemetry.position()` gives
    that drone's position within 10 s, `action.hold()` succeeds, `telemetry.flight_mode()` reads HOLD and the
    drone stays where it is, then `action.return_to_launch()` succeeds and the flight mode reads
    RETURN_TO_LAUNCH; mavsdk_server logs no request that timed out."""
    import asyncio
    import logging

    from mavsdk import System

    caplog.set_level(logging.DEBUG, logger="mavsdk_server")  # System() pipes mavsdk_server's console there
    port = _udp_port() if transport == "udp" else _tcp_port()
    mission = _run(tmp_path / "run", port, reaper, mavlink="udpout" if transport == "udp" else "tcpin",
                   flags=REALTIME)
    _bridge_up(transport, port)
    address = f"udpin://127.0.0.1:{port}" if transport == "udp" else f"tcpout://127.0.0.1:{port}"
    seen: dict = {}

    async def fly() -> None:
        drone = System(port=_tcp_port())  # mavsdk_server's own gRPC port: free, not the fixed 50051
        await drone.connect(system_address=address)
        try:
            async for state in drone.core.connection_state():
                if state.is_connected:
                    break
            t0 = time.monotonic()
            async for pos in drone.telemetry.position():
                seen["position"], seen["position_s"] = pos, time.monotonic() - t0
                break
            async for in_air in drone.telemetry.in_air():  # EXTENDED_SYS_STATE
                if in_air:
                    seen["in_air"] = in_air
                    break
            async for gps in drone.telemetry.gps_info():  # GPS_RAW_INT
                seen["gps"] = gps
                break
            async for home in drone.telemetry.home():  # HOME_POSITION, streamed (subscribed well after connect)
                seen["home"] = home
                break
            params = await drone.param.get_all_params()
            seen["params"] = sorted(p.name for p in [*params.int_params, *params.float_params])
            async for pos in drone.telemetry.position():  # out far enough that a return shows
                if _from_base((pos.latitude_deg, pos.longitude_deg)) >= RTL_FROM:
                    seen["far"] = _from_base((pos.latitude_deg, pos.longitude_deg))
                    break
            await drone.action.hold()
            async for mode in drone.telemetry.flight_mode():
                if mode.name == "HOLD":
                    seen["hold"] = mode.name
                    break
            held = []
            async for pos in drone.telemetry.position():  # 2 s of positions once it reads HOLD
                held.append((pos.latitude_deg, pos.longitude_deg))
                if len(held) >= HOLD_POSITIONS:
                    break
            seen["held"] = held
            await drone.action.arm()  # a flying drone is armed: ACCEPTED (MAVSDK 3 asks LOITER first: it holds)
            await drone.action.return_to_launch()
            async for mode in drone.telemetry.flight_mode():
                if mode.name == "RETURN_TO_LAUNCH":
                    seen["mode"] = mode.name
                    break
            async for pos in drone.telemetry.position():
                if _from_base((pos.latitude_deg, pos.longitude_deg)) <= seen["far"] - 3:
                    seen["home_bound"] = True
                    break
        finally:
            drone._stop_mavsdk_server()

    try:
        asyncio.run(asyncio.wait_for(fly(), 120))
    finally:
        _stop_mission(mission)
    pos = seen["position"]
    print(f"\n[mavsdk {transport}] first position {seen['position_s']:.2f} s after connecting")
    assert seen["position_s"] <= 10 and pos.relative_altitude_m == pytest.approx(GEO.cruise_alt_m, abs=0.01)
    assert _from_base((pos.latitude_deg, pos.longitude_deg)) <= GRID
    assert seen["in_air"] and seen["gps"].num_satellites > 0 and seen["gps"].fix_type.name == "FIX_3D"
    home = seen["home"]
    assert GEO.to_cell(home.latitude_deg, home.longitude_deg) == pytest.approx((GEO.base_x, GEO.base_y), abs=0.02)
    assert seen["params"] == sorted(PARAMS)  # all 10: none typed UINT8, which MAVSDK drops
    assert seen["hold"] == "HOLD" and len(set(seen["held"])) == 1, seen["held"]  # held its cell
    assert seen["mode"] == "RETURN_TO_LAUNCH" and seen["home_bound"]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    commands = [(c["drone"], c["command"]) for c in summary["commands"]]
    # to one drone: MAVSDK attached to a vehicle, not to the world (system 251); hold (and arm()'s own hold), RTL
    assert len({d for d, _ in commands}) == 1 and 1 <= commands[0][0] <= DRONES, commands
    assert [c for _, c in commands[:-1]] in (["hold"], ["hold", "hold"]), commands
    assert commands[-1][1] in ("return", "rtl"), commands
    server = [r.getMessage() for r in caplog.records if r.name == "mavsdk_server"]
    assert server and not [m for m in server if "time" in m.lower() and "out" in m.lower()], server


# Native MAVSDK 4 (the C++ library through its own binding) shares the import name `mavsdk` with MAVSDK-Python 3
# above: `make venv` installs it apart, in .venv/mavsdk4, and the client runs as its own process.
MAVSDK4 = os.path.join(os.path.dirname(os.path.dirname(sys.executable)), "mavsdk4")
MAVSDK4_CLIENT = os.path.join(os.path.dirname(__file__), "mavsdk4_client.py")
MAVSDK_COMPLAINT = re.compile(r"\|\s*(Warn|Error)\b|time(d)? ?out", re.IGNORECASE)


@pytest.mark.slow
@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_native_mavsdk4_reads_the_whole_vehicle_holds_arms_and_returns_it(tmp_path, reaper, transport):
    """MAVSDK 4.1: attaches to a drone; `in_air()` True, `gps_info()` a 3D fix, `home()` the base,
    `get_all_params()` 10 / 10; `hold()` (BRAKE) succeeds and reads HOLD, `arm()` succeeds, `return_to_launch()`
    succeeds and reads RETURN_TO_LAUNCH; the client process ends cleanly (it aborted on the denied BRAKE before)
    and MAVSDK logs no warning, error or timeout."""
    assert os.path.isdir(MAVSDK4), "MAVSDK 4 is not installed in .venv/mavsdk4: run `make venv`"
    port = _udp_port() if transport == "udp" else _tcp_port()
    mission = _run(tmp_path / "run", port, reaper, mavlink="udpout" if transport == "udp" else "tcpin",
                   flags=REALTIME)
    try:
        if transport == "tcp":
            _bridge_up(transport, port)
        url = f"udpin://127.0.0.1:{port}" if transport == "udp" else f"tcpout://127.0.0.1:{port}"
        client = subprocess.run([sys.executable, MAVSDK4_CLIENT, url], capture_output=True, text=True, timeout=180,
                                env={**os.environ, "PYTHONPATH": MAVSDK4})
    finally:
        _stop_mission(mission)
    assert client.returncode == 0, client.stderr[-3000:]
    # MAVSDK's own log (stderr: "[hh:mm:ss|Level] ..."): nothing it asked went unanswered or was refused
    complaints = [ln for ln in client.stderr.splitlines() if MAVSDK_COMPLAINT.search(ln)]
    assert not complaints, complaints
    got = json.loads(client.stdout.strip().splitlines()[-1])
    assert got["attached"] and 1 <= got["system_id"] <= DRONES, got
    assert got["in_air"] is True and got["gps"]["fix_type"] == "FIX_3D" and got["gps"]["num_satellites"] > 0
    assert GEO.to_cell(*got["home"]) == pytest.approx((GEO.base_x, GEO.base_y), abs=0.02)
    assert got["params"] == sorted(PARAMS)
    assert (got["hold"], got["mode_after_hold"]) == ("SUCCESS", "HOLD"), got
    assert got["arm"] == "SUCCESS" and got["armed"] is True, got
    assert (got["rtl"], got["mode_after_rtl"]) == ("SUCCESS", "RETURN_TO_LAUNCH"), got
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    commands = [(c["drone"], c["command"]) for c in summary["commands"]]
    assert commands[0] == (got["system_id"], "hold") and commands[-1][0] == got["system_id"], commands
    assert commands[-1][1] in ("return", "rtl"), commands


@pytest.mark.slow
def test_two_tcp_ground_stations_each_see_every_drone_and_one_flies_on_after_the_other_leaves(tmp_path, reaper):
    """`run --mavlink tcpin:…` with two ground stations at once: each gets every drone, the world and each
    other's answers, with no sequence gap; one RTLs drone 3 and leaves, the other then sets drone 2 to RTL."""
    port = _tcp_port()
    flags = list(REALTIME)
    flags[flags.index("--ticks") + 1] = "500"  # 25 s at 20 ticks/s: it ends by itself, and writes the bridge's stats
    p = _run(tmp_path / "run", port, reaper, mavlink="tcpin", flags=flags)
    first = _tcp_gcs(port, 90)
    second = _tcp_gcs(port, 30)
    everyone = set(range(1, DRONES + 1)) | {251}
    try:
        for g in (first, second):
            g.wait(lambda g: everyone <= set(g.heartbeats), 90, "every drone and the world")
        first.conn.mav.command_long_send(3, 1, mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)
        for g in (first, second):  # the answer goes to both: each sees every frame of drone 3
            g.wait(lambda g: any(a[0] == 3 for a in g.acks), 30, "drone 3's COMMAND_ACK")
        first.stop.set()
        first.join(5)
        first.conn.close()
        with second.lock:
            beats = second.heartbeats[2]
        second.wait(lambda g: g.heartbeats[2] >= beats + 5, 30, "drone 2's heartbeats after the first one left")
        second.conn.target_system = 2
        second.conn.set_mode("RTL")
        second.wait(lambda g: any(a[0] == 2 for a in g.acks), 30, "drone 2's COMMAND_ACK")
        assert second.conn.mav_loss == 0 and first.conn.mav_loss == 0, (first.conn.mav_loss, second.conn.mav_loss)
        _, err = p.communicate(timeout=240)
    finally:
        for g in (first, second):
            g.stop.set()
            g.join(5)
            g.conn.close()
        _stop_mission(p)
    assert p.returncode == 0, err[-3000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert [(c["drone"], c["command"]) for c in summary["commands"]] == [(3, "rtl"), (2, "return")]
    assert summary["mavlink"]["clients_accepted"] == 2 and summary["mavlink"]["clients_dropped_slow"] == 0
