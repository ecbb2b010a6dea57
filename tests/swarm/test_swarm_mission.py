"""Distributed missions end to end: parity with `emberswarm sim`, faults, signals, restarts, training.

Every test that starts processes is marked slow; every process is killed (process group) in a fixture
finalizer, also on failure, and every wait is bounded.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from protocol.session import free_port, loopback_endpoint

ROOT = Path(__file__).resolve().parents[2]
ENV_EXTRA = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
pytestmark = pytest.mark.slow


class Procs:
    """Every process started through it is SIGKILLed (whole process group) at teardown."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        self.started: list[subprocess.Popen] = []
        logs.mkdir(parents=True, exist_ok=True)

    def start(self, name: str, *args: str) -> subprocess.Popen:
        env = dict(os.environ)
        env.update(ENV_EXTRA)
        with (self.logs / f"{name}.log").open("ab") as log:
            p = subprocess.Popen([sys.executable, "-m", "emberswarm.cli", *args], cwd=ROOT, env=env, stdout=log,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, process_group=0)
        p.name = name
        self.started.append(p)
        return p

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")

    def stop_all(self) -> None:
        for p in self.started:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        for p in self.started:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                pass


class Watch:
    """The world's JSON status messages, seen from a Zenoh session of the test."""

    def __init__(self, endpoint: str, mission: str) -> None:
        from protocol import keys
        from protocol.session import open_session

        self.session = open_session("peer", [endpoint])
        self.status: dict = {}
        self.lock = threading.Lock()
        self.sub = self.session.declare_subscriber(keys.world_status(mission), self._on)

    def _on(self, sample) -> None:
        with self.lock:
            self.status = json.loads(sample.payload.to_bytes())

    def get(self) -> dict:
        with self.lock:
            return dict(self.status)

    def wait(self, pred, timeout: float, what: str) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            s = self.get()
            if s and pred(s):
                return s
            time.sleep(0.01)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}; last status {self.get()}")


@pytest.fixture
def procs(tmp_path):
    pr = Procs(tmp_path / "logs")
    try:
        yield pr
    finally:
        pr.stop_all()


@pytest.fixture
def watch():
    made: list[Watch] = []

    def make(endpoint: str, mission: str) -> Watch:
        made.append(Watch(endpoint, mission))
        return made[-1]

    try:
        yield make
    finally:
        for w in made:
            w.session.close()


def wait_exit(p: subprocess.Popen, timeout: float) -> int:
    try:
        return p.wait(timeout)
    except subprocess.TimeoutExpired as err:
        raise AssertionError(f"{getattr(p, 'name', p.pid)} did not exit within {timeout} s") from err


def endpoint() -> str:
    return loopback_endpoint(free_port())


def world_args(ep: str, out: Path, drones: int, ticks: int, *extra: str) -> list[str]:
    return ["world", "--listen", ep, "--mission", "t", "--drones", str(drones), "--ticks", str(ticks), "--grid",
            "40", "--seed", "5", "--algo", "heuristic", "--out", str(out), "--start-timeout", "60", *extra]


def agent_args(ep: str, *extra: str) -> list[str]:
    return ["agent", "--connect", ep, "--mission", "t", *extra]


# ------------------------------------------------------------------------------------------- parity


@pytest.mark.parametrize("algo,per_process", [("heuristic", 1), ("levy", 5)])
def test_run_matches_sim_exactly(tmp_path, procs, algo, per_process):
    from agent.factory import make_policy
    from core import config
    from core.counter_rng import episode_seed
    from world.episode import run_episode

    drones, ticks, grid, seed = 10, 100, 60, 7
    out = tmp_path / "run"
    p = procs.start("run", "run", "--drones", str(drones), "--ticks", str(ticks), "--grid", str(grid), "--seed",
                    str(seed), "--algo", algo, "--drones-per-process", str(per_process), "--out", str(out),
                    "--quiet", "--timeout", "240")
    assert wait_exit(p, 260) == 0, procs.log("run")
    got = json.loads((out / "summary.json").read_text())
    cfg = config.load(None, {"world": {"ticks": ticks, "grid": grid, "seed": seed}, "drones": {"count": drones}})
    ref = run_episode(cfg, make_policy(algo, cfg), episode_seed(seed, 0))
    e = got["episodes"][0]
    for key in ("burned_per_interval", "payload_per_interval", "seen_fraction", "burning_per_tick", "burned_total"):
        assert e[key] == ref.record[key], key
    # sim, the world node and train all go through world.episode: the same record, the same results schema
    from emberswarm.simulate import run as simulate
    from trainer.train import burned

    sim, _ = simulate(cfg, algo, make_policy(algo, cfg), 1, seed)
    assert {k: v for k, v in sim.items() if k != "timing"} == {k: got[k] for k in sim if k != "timing"}
    assert burned(cfg, make_policy(algo, cfg), episode_seed(seed, 0)) == e["burned_total"]
    assert got["config"] == cfg.to_dict() and got["algo"] == algo
    assert set(got) >= {"config", "algo", "episodes", "summary", "timing"}
    assert got["distributed"]["missed_actions"] == 0
    final = np.load(out / "final.npz")
    assert np.array_equal(final["state"], ref.final.cells)
    assert np.array_equal(final["rho_fire"], ref.final.rho_fire)
    assert np.array_equal(final["rho_cov"], ref.final.rho_cov)
    assert np.array_equal(final["seen"], ref.final.seen)
    assert np.array_equal(final["drone_xy"], np.stack([ref.final.x, ref.final.y], axis=1))


# ------------------------------------------------------------------------------------------- faults


def _hostile_frames(n: int, drones: int, tick: int) -> dict[str, list[tuple[str, bytes]]]:
    """``n`` frames of each class of bad input, as (key, frame) on the world's up keys, by the reason the
    world must count them under.  ``tick`` = a tick the mission has passed (for stale actions)."""
    from protocol import constants as C
    from protocol import keys
    from protocol.codec import Encoder
    from protocol.observation_codec import encode_action

    rng = random.Random(11)
    up = [keys.drone_up("t", i) for i in range(1, drones + 1)]
    me = {i: Encoder(i, C.COMP_AGENT) for i in range(1, drones + 1)}
    classes: dict[str, list[tuple[str, bytes]]] = {k: [] for k in (
        "bad_magic", "bad_crc", "truncated", "too_long", "sysid_mismatch", "stale_tick", "future_tick",
        "out_of_range", "unknown_id")}
    for k in range(n):
        d = 1 + k % drones
        good = encode_action(tick, 1, 0, 0, me[d])
        classes["bad_magic"].append((up[d - 1], bytes([rng.randrange(0, 0xFD)]) + rng.randbytes(rng.randrange(0, 80))))
        flipped = bytearray(good)
        flipped[10 + rng.randrange(len(good) - 12)] ^= 1 << rng.randrange(8)  # a payload or CRC bit
        classes["bad_crc"].append((up[d - 1], bytes(flipped)))
        classes["truncated"].append((up[d - 1], good[:rng.randrange(1, 11)]))
        # a 64 KB frame whose header claims a 255-byte payload
        classes["too_long"].append((up[d - 1], b"\xfd\xff\x00\x00" + rng.randbytes(64 * 1024 - 4)))
        other = 1 + (d % drones)  # another drone's system id on d's key
        classes["sysid_mismatch"].append((up[d - 1], encode_action(tick, 1, 0, 0, Encoder(other, C.COMP_AGENT))))
        classes["stale_tick"].append((up[d - 1], encode_action(rng.randrange(0, tick), 1, 0, 0, me[d])))
        classes["future_tick"].append((up[d - 1], encode_action(0xFFFF0000 + k, 1, 0, 0, me[d])))
        bad_move = me[d].mav.ember_action_encode(tick, C.MAX_MOVE + 1 + rng.randrange(100), 0, 0)
        classes["out_of_range"].append((up[d - 1], me[d].pack(bad_move, validate=False)))
        unused = drones + 1 + k % 20  # a drone id outside the mission
        classes["unknown_id"].append((keys.drone_up("t", unused),
                                      encode_action(tick, 1, 0, 0, Encoder(unused, C.COMP_AGENT))))
    return classes


def test_hostile_traffic_is_counted_by_reason_and_changes_nothing(tmp_path, procs, watch):
    """A bounded stream of every class of bad input into a lockstep mission: the world counts each frame
    under its reason, and the mission equals `emberswarm sim` of the same seed (a clean run)."""
    import zenoh

    from agent.factory import make_policy
    from core import config
    from core.counter_rng import episode_seed
    from protocol import keys
    from world.episode import run_episode

    drones, ticks, n, joins = 4, 1000, 12, 6
    ep, out = endpoint(), tmp_path / "w"
    # a long deadline: on a loaded machine no legitimate action may arrive late (it would count as stale)
    world = procs.start("world", *world_args(ep, out, drones, ticks, "--deadline-ms", "20000"))
    procs.start("agent", *agent_args(ep, "--count", str(drones)))
    w = watch(ep, "t")
    w.wait(lambda s: s["tick"] >= 5, 120, "the mission to fly")
    classes = _hostile_frames(n, drones, tick=3)
    pubs: dict[str, object] = {}
    for frames in classes.values():
        for key, frame in frames:
            if key not in pubs:
                pubs[key] = w.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            pubs[key].put(frame)
    # malformed join queries: no reply, counted as bad_magic.  All sent at once: each waits its whole
    # timeout for the reply that never comes, and one after the other they outlasted the mission.
    pending = [w.session.get(keys.world_join("t"), payload=bytes([k]) + b"junk", timeout=0.5) for k in range(joins)]
    for replies in pending:
        for _ in replies:
            pass
    at_end = w.get()["tick"]
    assert at_end < ticks, f"the mission ended ({at_end}) before the injection was over: raise ticks"
    assert wait_exit(world, 240) == 0, procs.log("world")
    got = json.loads((out / "summary.json").read_text())
    d = got["distributed"]
    want = {reason: len(frames) for reason, frames in classes.items()}
    want["bad_magic"] += joins
    assert d["rejected_frames"] == want, procs.log("world")[-2000:]
    assert d["missed_actions"] == 0 and d["lost_drones"] == 0

    cfg = config.load(None, {"world": {"ticks": ticks, "grid": 40, "seed": 5}, "drones": {"count": drones}})
    ref = run_episode(cfg, make_policy("heuristic", cfg), episode_seed(5, 0))
    e = got["episodes"][0]
    for key in ("burned_per_interval", "payload_per_interval", "seen_fraction", "burned_total"):
        assert e[key] == ref.record[key], key


def test_killed_agent_is_lost_within_2s_and_a_restarted_one_rejoins(tmp_path, procs, watch):
    ep = endpoint()
    out = tmp_path / "w"
    world = procs.start("world", *world_args(ep, out, 3, 150, "--sync", "realtime", "--hz", "20"))
    agents = [procs.start(f"agent{i}", *agent_args(ep)) for i in range(3)]
    w = watch(ep, "t")
    w.wait(lambda s: s["tick"] >= 15 and s["drones"] == 3, 90, "the mission to fly with 3 drones")
    os.kill(agents[0].pid, signal.SIGKILL)
    t_kill = time.monotonic()
    w.wait(lambda s: s["lost"] == 1 and s["drones"] == 2, 2.0, "the killed drone to be marked lost")
    lost_after = time.monotonic() - t_kill
    assert lost_after < 2.0
    procs.start("agent0b", *agent_args(ep))
    s = w.wait(lambda s: s["drones"] == 3, 60, "the restarted agent to rejoin")
    assert s["tick"] < 150
    assert wait_exit(world, 60) == 0, procs.log("world")
    got = json.loads((out / "summary.json").read_text())
    d = got["distributed"]
    assert d["lost_drones"] == 1 and d["rejoins"] == 1 and d["drones_alive_at_end"] == 3
    assert got["episodes"][0]["ticks"] == 150
    assert "(re)joined" in procs.log("world")


def test_malformed_and_spoofed_frames_are_rejected_and_counted(tmp_path, procs, watch):
    from protocol import constants as C
    from protocol import keys
    from protocol.codec import Encoder
    from protocol.observation_codec import encode_action

    ep = endpoint()
    out = tmp_path / "w"
    world = procs.start("world", *world_args(ep, out, 2, 120, "--sync", "realtime", "--hz", "30"))
    for i in range(2):
        procs.start(f"agent{i}", *agent_args(ep))
    w = watch(ep, "t")
    s = w.wait(lambda s: s["tick"] >= 10 and s["drones"] == 2, 90, "the mission to start")
    rng = random.Random(0)
    up1 = keys.drone_up("t", 1)
    good = encode_action(s["tick"] + 1, 0, 0, 0, Encoder(1, C.COMP_AGENT))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    sent = {
        "bad_magic": [bytes(rng.randrange(1, 256) | 1 for _ in range(30)) for _ in range(5)],
        "sysid_mismatch": [encode_action(s["tick"] + 1, 0, 0, 0, Encoder(2, C.COMP_AGENT))],  # drone 2 on key 1
        "compid_mismatch": [encode_action(s["tick"] + 1, 0, 0, 0, Encoder(1, C.COMP_VEHICLE))],
        "bad_crc": [bytes(bad_crc)],
        "unknown_id": [encode_action(s["tick"] + 1, 0, 0, 0, Encoder(9, C.COMP_AGENT))],
        "stale_tick": [encode_action(0, 0, 0, 0, Encoder(1, C.COMP_AGENT))],
        "truncated": [good[:15]],
    }
    for reason, frames in sent.items():
        key = keys.drone_up("t", 9) if reason == "unknown_id" else up1
        for f in frames:
            if reason == "bad_magic" and f[0] == 0xFD:
                f = b"\x00" + f[1:]
            w.session.put(key, f)
    w.session.put(keys.drone_up("t", 1), b"")  # empty
    assert wait_exit(world, 60) == 0, procs.log("world")
    got = json.loads((out / "summary.json").read_text())
    rej = got["distributed"]["rejected_frames"]
    for reason in sent:
        assert rej.get(reason, 0) >= 1, (reason, rej)
    assert got["episodes"][0]["ticks"] == 120
    assert got["distributed"]["lost_drones"] == 0


def test_sigint_of_run_leaves_no_process_behind(tmp_path, procs):
    out = tmp_path / "run"
    p = procs.start("run", "run", "--drones", "3", "--ticks", "100000", "--grid", "40", "--algo", "heuristic",
                    "--sync", "realtime", "--hz", "5", "--out", str(out), "--quiet")
    pids_file = out / "logs" / "pids.json"
    deadline = time.monotonic() + 90
    pids: dict = {}
    while time.monotonic() < deadline:
        if pids_file.exists():
            pids = json.loads(pids_file.read_text())
            world_log = out / "logs" / "world.log"
            started = {"world", "recorder", "agent-000", "agent-001", "agent-002"}
            if started <= set(pids) and world_log.exists() and "starting with 3" in world_log.read_text():
                break
        time.sleep(0.2)
    else:
        raise AssertionError(f"run did not start its mission: {pids}")
    os.kill(p.pid, signal.SIGINT)
    assert wait_exit(p, 30) == 128 + signal.SIGINT
    for name, pid in pids.items():
        for probe in (os.kill, os.killpg):
            with pytest.raises(ProcessLookupError):
                probe(pid, 0)
                raise AssertionError(f"{name} (pid {pid}) survived")


def test_agents_survive_a_world_restart(tmp_path, procs, watch):
    ep = endpoint()
    world = procs.start("world1", *world_args(ep, tmp_path / "w1", 2, 1000, "--sync", "realtime", "--hz", "20"))
    agents = [procs.start(f"agent{i}", *agent_args(ep)) for i in range(2)]
    w = watch(ep, "t")
    w.wait(lambda s: s["tick"] >= 10 and s["drones"] == 2, 90, "the first mission to fly")
    os.kill(world.pid, signal.SIGKILL)
    wait_exit(world, 10)
    world2 = procs.start("world2", *world_args(ep, tmp_path / "w2", 2, 60))
    assert wait_exit(world2, 90) == 0, procs.log("world2")
    got = json.loads((tmp_path / "w2" / "summary.json").read_text())
    assert got["distributed"]["absent_at_start"] == 0 and got["distributed"]["missed_actions"] == 0
    for a in agents:  # they re-joined the new world and left at its end
        assert wait_exit(a, 30) == 0
        assert "joining again" in procs.log(a.name)


# ------------------------------------------------------------------------------------------- training


SMALL_TRAIN = (Path(__file__).resolve().parents[1] / "small_train.toml").read_text()


def test_online_training_changes_the_policy_and_the_trainer_resumes(tmp_path, procs, watch):
    scen = tmp_path / "small.toml"
    scen.write_text(SMALL_TRAIN)
    ep = endpoint()
    tdir = tmp_path / "trainer"
    trainer = procs.start("trainer1", "trainer", "--connect", ep, "--mission", "t", "--out", str(tdir),
                          "--config", str(scen), "--checkpoint-s", "2")
    # 1200 ticks at 15 Hz (80 s): the kill and the resume must happen mid-mission, also on a loaded machine
    world = procs.start("world", *world_args(ep, tmp_path / "w", 4, 1200, "--config", str(scen), "--sync",
                                             "realtime", "--hz", "15"))
    world_args_algo = ["--algo", "hg"]
    for i in range(2):
        procs.start(f"agent{i}", *agent_args(ep, "--count", "2", *world_args_algo, "--batch", "8"))
    w = watch(ep, "t")
    s1 = w.wait(lambda s: s["policy_version"] > 1, 120, "agents to act with trained weights")
    # kill the trainer mid-mission: the agents keep flying, a new trainer resumes from trainer.pt
    deadline = time.monotonic() + 60
    while not (tdir / "trainer.pt").exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert (tdir / "trainer.pt").exists()
    time.sleep(2.5)
    os.kill(trainer.pid, signal.SIGKILL)
    wait_exit(trainer, 10)
    at_kill = w.get()
    w.wait(lambda s: s["tick"] >= at_kill["tick"] + 10, 30, "agents to keep flying without a trainer")
    procs.start("trainer2", "trainer", "--connect", ep, "--mission", "t", "--out", str(tdir), "--config", str(scen))
    deadline = time.monotonic() + 60
    while "resumed from" not in procs.log("trainer2") and time.monotonic() < deadline:
        time.sleep(0.2)
    assert "resumed from" in procs.log("trainer2")
    s2 = w.wait(lambda s: s["policy_version"] > at_kill["policy_version"], 120, "the resumed trainer's weights")
    assert not s2["end"], "the mission ended before the resumed trainer's weights arrived"
    assert s2["policy_version"] > s1["policy_version"]
    # What this test asks is answered: the rest of the mission is not waited for (the summary's
    # policy_version_max is checked by test_run_with_train_checkpoints_and_agents_use_new_weights).
    world.terminate()
    wait_exit(world, 30)


# ------------------------------------------------------------------------------------------- multi-host


def _tcp_peers_of(port: int) -> set[str]:
    """Local IPv4 addresses of the established TCP connections to ``port`` (from /proc/net/tcp)."""
    out = set()
    try:
        lines = Path("/proc/net/tcp").read_text().splitlines()[1:]
    except OSError:
        return out
    for line in lines:
        local, remote, st = line.split()[1:4]
        _, rport = remote.split(":")
        if int(rport, 16) == port and st == "01":
            lip = local.split(":")[0]
            out.add(".".join(str(b) for b in reversed(bytes.fromhex(lip))))
    return out


def test_mission_through_a_router_with_agents_on_other_addresses(tmp_path, procs, watch):
    port = free_port()
    router = loopback_endpoint(port)
    procs.start("router", "router", "--listen", router)
    world = procs.start("world", "world", "--mode", "client", "--connect", router, "--mission", "t", "--drones", "2",
                        "--ticks", "100", "--grid", "40", "--algo", "heuristic", "--out", str(tmp_path / "w"),
                        "--sync", "realtime", "--hz", "20")
    for i, host in enumerate(("127.0.0.2", "127.0.0.3")):
        procs.start(f"agent{i}", "agent", "--mode", "client", "--connect", f"{router}#bind={host}:0",
                    "--mission", "t")
    w = watch(router, "t")
    w.wait(lambda s: s["drones"] == 2 and s["tick"] >= 5, 90, "the mission to fly through the router")
    peers = _tcp_peers_of(port)
    if Path("/proc/net/tcp").exists():
        assert {"127.0.0.2", "127.0.0.3"} <= peers, peers
    assert wait_exit(world, 60) == 0, procs.log("world")
    got = json.loads((tmp_path / "w" / "summary.json").read_text())
    assert got["episodes"][0]["ticks"] == 100 and got["distributed"]["lost_drones"] == 0


# ------------------------------------------------------------------------------------------- run supervision


def _start_run(procs, out: Path, sync: str, *extra: str, ticks: int = 150, drones: int = 4):
    """`emberswarm run` with one drone per agent process; returns (process, pids) once the mission flies."""
    p = procs.start("run", "run", "--algo", "heuristic", "--drones", str(drones), "--ticks", str(ticks), "--grid",
                    "40", "--seed", "4", "--sync", sync, "--hz", "25", "--drones-per-process", "1", "--out",
                    str(out), "--quiet", "--timeout", "240", *extra)
    pids_file, world_log = out / "logs" / "pids.json", out / "logs" / "world.log"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if (pids_file.exists() and world_log.exists() and "starting with" in world_log.read_text()
                and "drone" in world_log.read_text().split("starting with")[-1]):
            break
        if p.poll() is not None:
            raise AssertionError(f"run exited {p.returncode} before its mission flew:\n{procs.log('run')}")
        time.sleep(0.1)
    else:
        raise AssertionError("run did not start its mission")
    time.sleep(1.0)  # some ticks flown (realtime: 25 of them)
    return p, json.loads(pids_file.read_text())


def _stats_ids(out: Path, name: str) -> list[int]:
    return json.loads((out / "logs" / f"{name}.stats.json").read_text())["ids"]


def _assert_no_child_left(out: Path) -> None:
    """Every pid run ever started (pids.json keeps restarted ones as name@life) is gone."""
    pids = json.loads((out / "logs" / "pids.json").read_text())
    for name, pid in pids.items():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
            raise AssertionError(f"{name} (pid {pid}) outlived run")


@pytest.mark.parametrize("sync", ["realtime", "lockstep"])
def test_run_flies_on_when_agent_processes_are_killed(tmp_path, procs, sync):
    out = tmp_path / "run"
    # Lockstep flies as fast as the machine: 60 ticks/s on a loaded day here, over 150 on a quiet one, so
    # its mission must outlast _start_run's 1 s of flight for the kills to land mid-mission.
    ticks = 150 if sync == "realtime" else 1500
    p, pids = _start_run(procs, out, sync, ticks=ticks)
    victims = ["agent-001", "agent-003"]
    ids = sorted(i for v in victims for i in _stats_ids(out, v))
    for v in victims:
        os.kill(pids[v], signal.SIGKILL)
    assert wait_exit(p, 180) == 0, procs.log("run")
    got = json.loads((out / "summary.json").read_text())
    assert got["episodes"][0]["ticks"] == ticks  # every tick flown
    assert got["lost_drones"] == ids and sorted(map(int, got["lost_at_tick"])) == ids
    assert all(0 < t < ticks for t in got["lost_at_tick"].values())
    d = got["distributed"]
    assert d["lost_drones"] == 2 and d["drones_alive_at_end"] == 2 and d["rejoins"] == 0
    assert sorted(e["process"] for e in d["process_deaths"]) == victims
    assert all(e["code"] == -signal.SIGKILL and not e["restarted"] for e in d["process_deaths"])
    if sync == "lockstep":  # the world waited for no dead drone beyond --deadline-ms (1 s): a few misses at most
        assert d["missed_actions"] <= 2 * 2
    assert "died with code -9" in procs.log("run")
    _assert_no_child_left(out)


@pytest.mark.parametrize("sync", ["realtime", "lockstep"])
def test_restarted_agents_rejoin_at_the_base(tmp_path, procs, sync):
    out = tmp_path / "run"
    ticks = 250 if sync == "realtime" else 1500  # lockstep flies ~60 ticks/s here: time for the restart
    p, pids = _start_run(procs, out, sync, "--restart-agents", ticks=ticks)
    for v in ("agent-000", "agent-002"):
        os.kill(pids[v], signal.SIGKILL)
    assert wait_exit(p, 180) == 0, procs.log("run")
    got = json.loads((out / "summary.json").read_text())
    d = got["distributed"]
    assert got["episodes"][0]["ticks"] == ticks
    assert len(got["lost_drones"]) == 2 and got["rejoins"] == 2 and d["rejoins"] == 2
    assert d["restarts"] == 2 and d["drones_alive_at_end"] == 4
    assert [e["tick"] for e in d["rejoined"]] >= [e["tick"] for e in d["lost"]]
    now = json.loads((out / "logs" / "pids.json").read_text())
    assert now["agent-000@1"] == pids["agent-000"] and now["agent-000"] != pids["agent-000"]
    _assert_no_child_left(out)


def test_a_killed_recorder_is_restarted_and_the_old_file_recovers(tmp_path, procs):
    from mcap.reader import make_reader

    out = tmp_path / "run"
    p, pids = _start_run(procs, out, "realtime", drones=2)
    os.kill(pids["recorder"], signal.SIGKILL)
    assert wait_exit(p, 180) == 0, procs.log("run")
    got = json.loads((out / "summary.json").read_text())
    rec = got["recording"]
    assert rec["files"] == ["mission.mcap", "mission.1.mcap"]
    (gap,) = rec["gaps"]
    assert 0 < gap["from_tick"] <= gap["to_tick"] < 150 and gap["file"] == "mission.1.mcap"
    assert "ticks" in procs.log("run") and "missing from the recording" in procs.log("run")
    # run's recorder decodes its views after the mission (--views-after): the killed one left the wire only,
    # and the views come from it in a second step
    fixed, viewed = tmp_path / "fixed.mcap", tmp_path / "viewed.mcap"
    for step in (["--recover", str(out / "mission.mcap"), "--out", str(fixed)],
                 ["--add-views", str(fixed), "--out", str(viewed)]):
        r = subprocess.run([sys.executable, "-m", "emberswarm.cli", "record", *step], capture_output=True, text=True,
                           timeout=60, cwd=ROOT)
        assert r.returncode == 0, r.stderr

    def ticks_in(path: Path) -> int:
        with path.open("rb") as f:
            return sum(1 for _, ch, _ in make_reader(f).iter_messages() if ch.topic == "/drones")

    assert ticks_in(fixed) == 0 and ticks_in(viewed) > 0 and ticks_in(out / "mission.1.mcap") > 0
    assert ticks_in(viewed) + ticks_in(out / "mission.1.mcap") <= 150
    _assert_no_child_left(out)


def test_a_killed_world_ends_run_nonzero_with_one_line(tmp_path, procs):
    out = tmp_path / "run"
    p, pids = _start_run(procs, out, "realtime", ticks=100000)
    os.kill(pids["world"], signal.SIGKILL)
    assert wait_exit(p, 60) == 1
    lines = [ln for ln in procs.log("run").splitlines() if ln.startswith("emberswarm run:")]
    assert len(lines) == 1 and "the world" in lines[0] and "code -9" in lines[0], lines
    _assert_no_child_left(out)


def test_run_with_train_checkpoints_and_agents_use_new_weights(tmp_path, procs):
    scen = tmp_path / "small.toml"
    scen.write_text(SMALL_TRAIN)
    out = tmp_path / "run"
    p = procs.start("run", "run", "--config", str(scen), "--drones", "4", "--ticks", "150", "--grid", "40",
                    "--algo", "hg", "--train", "--drones-per-process", "2", "--sync", "realtime", "--hz", "20",
                    "--out", str(out), "--quiet", "--timeout", "200")
    assert wait_exit(p, 220) == 0, procs.log("run")
    got = json.loads((out / "summary.json").read_text())
    assert got["distributed"]["policy_version_max"] > 1
    assert got["distributed"]["agent_stats"]["transitions_sent"] > 0
    assert (out / "trainer.pt").exists() and (out / "policy.safetensors").exists()
    assert "stopped:" in (out / "logs" / "trainer.log").read_text()  # SIGTERM -> final checkpoint


def test_run_with_a_swarm_too_big_for_its_chosen_base_says_why_and_spawns_nothing(tmp_path):
    """A base radius the scenario chose is kept (an unchosen one widens: tests/world/test_base_radius.py)."""
    out = tmp_path / "run"
    scenario = tmp_path / "base.toml"
    scenario.write_text("[drones]\nbase_radius = 6.0\n")
    r = subprocess.run([sys.executable, "-m", "emberswarm.cli", "run", "--drones", "250", "--grid", "60",
                        "--config", str(scenario), "--algo", "heuristic", "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "config error: drones.count = 250 does not fit the base" in r.stderr
    assert not (out / "logs" / "pids.json").exists()
