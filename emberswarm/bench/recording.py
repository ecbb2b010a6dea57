"""Recorder benchmark (``emberswarm bench record``): throughput for small messages and the zero-drop check.

1. ``inprocess``: pre-built EMBER_ACTION frames (22 B) on 50 drone keys through :class:`McapRecorder`
   (views on and off): the recorder's own cost, no transport.
2. ``zenoh_flood``: a publisher process puts small frames as fast as it can (congestion control BLOCK);
   this process records them over Zenoh on loopback: end-to-end msgs/s and CPU s per 1k messages.
3. ``snapshot_views``: CPU ms of the decoded views of one snapshot (images + Grid) at 300 x 300 and
   1000 x 1000, full size (``view_max_px`` 0) against the default block reduction.
4. ``zenoh_mission``: a synthetic mission at a default rate (50 drones, 300x300 grid, 10 ticks/s,
   snapshot every 10 ticks, as ``nodes/world.py`` defaults) is recorded; every published message must
   be in the file (``dropped`` = published - recorded = 0).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from protocol import constants as C
from protocol import keys
from protocol.codec import Encoder
from protocol.observation_codec import encode_action
from protocol.payloads import Snapshot
from protocol.runtime import Runtime
from protocol.session import free_port, loopback_endpoint, open_session
from recording import foxglove_views as fv
from recording.mcap_recorder import LiveRecorder, McapRecorder
from recording.synthetic import mission_frames, publish, wait_matching

from ..flags import flag


def _action_frames(n: int, mission: str, drones: int = 50) -> list[tuple[str, bytes]]:
    encs = {d: Encoder(d, C.COMP_AGENT) for d in range(1, drones + 1)}
    ks = {d: keys.drone_up(mission, d) for d in encs}
    out = []
    for i in range(n):
        d = 1 + i % drones
        out.append((ks[d], encode_action(i // drones, i % 9, 0, 0, encs[d])))
    return out


def _inprocess(n: int, views: bool, tmp: Path) -> dict:
    frames = _action_frames(n, "bench")
    rec = McapRecorder(tmp / f"inproc_{views}.mcap", "bench", views=views)
    base = time.time_ns()
    t0, c0 = time.perf_counter(), time.process_time()
    for i, (k, d) in enumerate(frames):
        rec.handle(k, d, base + i)
    rec.close()
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    nbytes = sum(len(d) for _, d in frames)
    return {"views": views, "messages": n, "msg_per_s": round(n / dt), "MB_per_s": round(nbytes / dt / 1e6, 2),
            "msg_per_cpu_s": round(n / max(cpu, 1e-9)), "cpu_s": round(cpu, 3),
            "file_MB": round(os.path.getsize(rec.path) / 1e6, 3)}


def _snapshot_views(grids=(300, 1000), repeats: int = 5) -> list[dict]:
    """Best-of-``repeats`` CPU time of ``foxglove_views.snapshot_views`` on a synthetic mid-mission snapshot."""
    rows = []
    for n in grids:
        rng = np.random.default_rng(n)
        rho = rng.integers(0, 5000, (2, n, n), dtype=np.uint16)
        snap = Snapshot(0, n, rng.integers(0, 4, (n, n), dtype=np.uint8), rho[0], rho[1], rng.random((n, n)) < 0.3,
                        np.arange(1, 11), rng.integers(0, n, (10, 2)))
        for max_px in (0, fv.VIEW_MAX_PX):
            best = float("inf")
            for _ in range(repeats):
                c0 = time.process_time()
                images, grid = fv.snapshot_views(snap, 0, max_px)
                best = min(best, time.process_time() - c0)
            rows.append({"grid": n, "view_max_px": max_px, "k": fv.reduction(n, max_px), "cpu_ms": round(1e3 * best, 2),
                         "view_MB": round((sum(map(len, images.values())) + len(grid)) / 1e6, 3)})
    return rows


def _counts(path: Path) -> dict[str, int]:
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    return {c.topic: s.statistics.channel_message_counts.get(c.id, 0) for c in s.channels.values()}


def _publisher(endpoint: str, what: str, n: int, mission: str) -> subprocess.Popen:
    code = ("import sys; from emberswarm.bench.recording import _publish_main; "
            f"_publish_main({endpoint!r}, {what!r}, {n}, {mission!r})")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=str(Path(__file__).resolve().parents[2]))


def _publish_main(endpoint: str, what: str, n: int, mission: str) -> None:
    """Child process: connect, wait for the recorder's subscriber, publish, print {"published": {...}}."""
    with open_session("peer", connect=[endpoint], listen=[]) as s:
        if not wait_matching(s, keys.world_tick(mission), 20.0):
            print(json.dumps({"error": "no subscriber"}), flush=True)
            return
        if what == "flood":
            frames = _action_frames(n, mission)
            hz = 0.0
        else:
            frames = list(mission_frames(mission, drones=50, ticks=n, grid=300, snapshot_every=10))
            hz = 10.0
        counts: dict[str, int] = {}
        for k, _ in frames:
            counts[k] = counts.get(k, 0) + 1
        t0 = time.perf_counter()
        publish(s, frames, hz=hz)
        dt = time.perf_counter() - t0
        print(json.dumps({"published": counts, "publish_s": dt}), flush=True)
        sys.stdin.readline()  # keep the session (and its queues) open until the recorder has everything


def _over_zenoh(what: str, n: int, tmp: Path, timeout: float = 120.0) -> dict:
    mission = "bench"
    port = free_port()
    ep = loopback_endpoint(port)
    path = tmp / f"zenoh_{what}.mcap"
    with Runtime("peer", listen=[ep], timestamping=True) as rt:  # as nodes/recorder.py opens it
        proc = None
        try:
            rec = McapRecorder(path, mission, views=True)
            live = LiveRecorder(rt, rec).start()
            proc = _publisher(ep, what, n, mission)
            c0, t0 = time.process_time(), time.perf_counter()
            line = proc.stdout.readline()
            info = json.loads(line) if line.startswith("{") else {"error": "publisher: " + line}
            want = sum(info.get("published", {}).values())
            # wait until everything arrived and is written (or nothing more comes for 2 s)
            first = last = None
            seen, still = -1, time.monotonic()
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                n = sum(rec.counts.get(k, 0) for k in info.get("published", {}))
                now = time.perf_counter()
                if n and first is None:
                    first = now
                if n != seen:
                    seen, still, last = n, time.monotonic(), now
                if n >= want or time.monotonic() - still > 2.0:
                    break
                time.sleep(0.01)
            wall = time.perf_counter() - t0
            cpu = time.process_time() - c0
            proc.stdin.write("done\n")
            proc.stdin.flush()
            proc.wait(timeout=30)
            stats = live.stop()
        finally:
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    if "published" not in info:
        return {"error": info.get("error")}
    pub = info["published"]
    got = _counts(path)
    published = sum(pub.values())
    recorded = sum(got.get(k, 0) for k in pub)
    res = {"published": published, "recorded": recorded, "dropped": published - recorded,
           "channels_equal": all(got.get(k, 0) == v for k, v in pub.items()),
           "publish_s": round(info["publish_s"], 3), "wall_s": round(wall, 3),
           "recorder_cpu_s": round(cpu, 3), "file_MB": round(os.path.getsize(path) / 1e6, 3),
           "messages_in_file": stats["messages"]}
    if what == "flood":
        res["msg_per_s"] = round(recorded / max((last or 0) - (first or 0), 1e-9))
        res["cpu_ms_per_1k_msgs"] = round(1000 * cpu / max(recorded, 1) * 1000, 2)
    else:
        res["recorder_cpu_pct"] = round(100 * cpu / max(wall, 1e-9), 1)
    return res


def run_bench(messages: int = 100_000, size: int = 40, zenoh: bool = True, mission_ticks: int = 50) -> dict:
    del size  # the frames are real EMBER_ACTION frames (22 B); kept for the CLI contract
    with tempfile.TemporaryDirectory(prefix="emberswarm-bench-") as d:
        tmp = Path(d)
        out = {"inprocess": [_inprocess(messages, True, tmp), _inprocess(messages, False, tmp)],
               "frame_bytes": 22, "snapshot_views": _snapshot_views()}
        if zenoh:
            out["zenoh_flood"] = _over_zenoh("flood", messages, tmp)
            out["zenoh_mission"] = _over_zenoh("mission", mission_ticks, tmp)
    return out


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (
    flag("--messages", type=int, default=100_000, help="small messages for the throughput run"),
    flag("--no-zenoh", action="store_true", help="skip the over-Zenoh runs"),
)


def command(args) -> dict:
    """`emberswarm bench record`: the MCAP recorder's throughput and its zero-drop check."""
    return run_bench(messages=args.messages, zenoh=not args.no_zenoh)
