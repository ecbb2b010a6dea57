"""`emberswarm bench mavlink`: what the ground-station bridge costs and how fast a command comes back.

1. ``intervals``: in-process, :class:`protocol.gcs.GroundView` with 50 and 250 drones: frames and bytes of
   one telemetry interval, and its CPU; at ``rate`` Hz that is the bridge's share of one core.
2. ``mission_cost``: lockstep missions of `emberswarm run` without and with ``--mavlink`` (nobody
   listening: the bridge encodes and sends all the same), in pairs, in the same run: the paired drop of
   ticks/s, as `bench distributed --record` does for the recorder; and, less noisy, the bridge process's
   own CPU seconds as a share of all the machine's cores over its run (what it took from the mission).
   The order inside a pair alternates (off-on, on-off, ...), so a machine that slows down or speeds up
   during the run does not bias the drop.
3. ``round_trip``: a realtime mission at ``hz`` ticks/s with the bridge; a pymavlink ground station sends
   RTL and DO_SET_MODE commands and times each COMMAND_ACK: median and p99, in ms and in ticks.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import threading
import time
from pathlib import Path

from core.config import Config
from emberswarm.bench import cpu_share_pct, ticking_s
from emberswarm.run import run_mission
from emberswarm.stats import paired_drop_pct
from nodes.bridge import geo_from_config
from protocol import constants as C
from protocol.codec import Encoder, mavlink
from protocol.gcs import COPTER_AUTO, GroundView
from protocol.gcs_links import DEFAULT_RATE_HZ
from protocol.session import free_port

from ..flags import CONFIG, DRONES, GRID, TICKS, flag, positive_float

INTERVAL_DRONES = (50, 250)


def _observation(drone: int, tick: int):
    msg = mavlink.MAVLink_ember_observation_message(tick, 10 + drone % 200, 20 + tick % 50, 300, [0] * 25, [0] * 25,
                                                    0, 0, 0, 10, 9000, 0, 0, 0.0, [0] * 8)
    return mavlink.MAVLink(None).decode(bytearray(Encoder(drone, C.COMP_VEHICLE).pack(msg)))


def intervals(repeats: int = 20) -> list[dict]:
    geo = geo_from_config(Config().to_dict())  # the default [geo] origin
    rows = []
    for n in INTERVAL_DRONES:
        view = GroundView(geo)
        for d in range(1, n + 1):
            view.on_observation(_observation(d, 1), 100)
        view.on_status({"tick": 1, "burning": 5, "burned": 9})
        best, frames = float("inf"), []
        for _ in range(repeats):
            c0 = time.process_time()
            frames = view.interval(100)
            best = min(best, time.process_time() - c0)
        rows.append({"drones": n, "frames_per_interval": len(frames), "bytes_per_interval": sum(map(len, frames)),
                     "cpu_ms_per_interval": round(1e3 * best, 3)})
    return rows


def _mission(args, mavlink_out: str | None, out: str, sync: str = "lockstep", hz: float = 10.0,
             drones: int | None = None) -> dict:


    ns = argparse.Namespace(
        config=args.config, drones=drones or args.drones, ticks=args.ticks, grid=args.grid, seed=0,
        algo="heuristic", train=False, drones_per_process=25, policy=None, out=out, mission="bench", sync=sync,
        hz=hz, deadline_ms=1000.0, start_timeout=300.0, stop_timeout=5.0, timeout=900.0, quiet=True, bench=True,
        no_record=True, view=False, mavlink=mavlink_out, mavlink_rate=args.rate)
    rc = run_mission(ns)
    if rc != 0:
        return {"error": f"run exited {rc}"}
    s = json.loads((Path(out) / "summary.json").read_text())
    return {"ticks_per_s": round(s["timing"]["ticks_per_s"], 2), "mavlink": s.get("mavlink", {})}


def mission_cost(args) -> dict:
    pairs = []
    for i in range(max(1, args.repeats)):
        row = {}
        for bridge in ((False, True) if i % 2 == 0 else (True, False)):
            with tempfile.TemporaryDirectory(prefix="ember-bench-mav-") as tmp:
                out = f"udpout:127.0.0.1:{free_port()}" if bridge else None
                row[bridge] = _mission(args, out, tmp)
        if all("error" not in r for r in row.values()):
            pairs.append((row[False], row[True]))
    without, with_ = [a["ticks_per_s"] for a, _ in pairs], [b["ticks_per_s"] for _, b in pairs]
    # the bridge's own CPU against all the machine's cores, over its own run and over the mission's ticking
    cpu = [b["mavlink"].get("cpu_s") for _, b in pairs]
    share = [cpu_share_pct(c, b["mavlink"]["wall_s"]) for c, (_, b) in zip(cpu, pairs, strict=True)]
    share_ticking = [cpu_share_pct(c, ticking_s(args.ticks, t)) for c, t in zip(cpu, with_, strict=True)]
    return {"drones": args.drones, "ticks": args.ticks, "grid": args.grid, "rate_hz": args.rate,
            "bridge_cpu_s": cpu, "bridge_cpu_pct_of_machine": share, "bridge_cpu_pct_of_ticking": share_ticking,
            "order": "alternating, pair 0 without first",
            "ticks_per_s_without": without, "ticks_per_s_with": with_, **paired_drop_pct(without, with_),
            "bridge_sent": [b["mavlink"].get("sent") for _, b in pairs]}


def round_trip(args, hz: float = 20.0, drones: int = 10, commands: int = 40) -> dict:
    from pymavlink import mavutil


    port = free_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
                                     dialect="common")
    seen: set[int] = set()
    sent: dict[int, float] = {}  # drone id -> send time of its command awaiting an ACK
    times: list[float] = []
    stop = threading.Event()

    def listen() -> None:
        while not stop.is_set():
            m = gcs.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            if m.get_type() == "HEARTBEAT":
                seen.add(m.get_srcSystem())
            elif m.get_type() == "COMMAND_ACK" and m.get_srcSystem() in sent:
                times.append(time.monotonic() - sent.pop(m.get_srcSystem()))

    def command() -> None:
        deadline = time.monotonic() + 60
        while not stop.is_set() and not set(range(1, drones + 1)) <= seen and time.monotonic() < deadline:
            time.sleep(0.05)
        for i in range(commands):
            if stop.is_set():
                return
            d = 1 + i % drones
            sent[d] = time.monotonic()
            if i % 2 == 0:
                gcs.mav.command_long_send(d, 1, mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)
            else:
                gcs.mav.command_long_send(d, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, COPTER_AUTO, 0, 0, 0, 0, 0)
            time.sleep(0.25)

    threads = [threading.Thread(target=listen, daemon=True), threading.Thread(target=command, daemon=True)]
    for t in threads:
        t.start()
    ticks = args.ticks
    try:
        with tempfile.TemporaryDirectory(prefix="ember-bench-rtt-") as tmp:
            args2 = argparse.Namespace(**{**vars(args), "ticks": max(ticks, int(hz * (commands * 0.25 + 20)))})
            _mission(args2, f"udpout:127.0.0.1:{port}", tmp, sync="realtime", hz=hz, drones=drones)
    finally:
        stop.set()
        for t in threads:
            t.join(5)
        gcs.close()
    ms = sorted(1e3 * t for t in times)
    tick_ms = 1e3 / hz
    p99 = ms[min(len(ms) - 1, int(round(0.99 * (len(ms) - 1))))] if ms else None
    return {"hz": hz, "drones": drones, "commands": commands, "acks": len(ms),
            "median_ms": round(statistics.median(ms), 1) if ms else None,
            "p99_ms": None if p99 is None else round(p99, 1),
            "median_ticks": round(statistics.median(ms) / tick_ms, 2) if ms else None,
            "p99_ticks": None if p99 is None else round(p99 / tick_ms, 2)}


def run_bench(args) -> dict:
    return {"intervals": intervals(), "mission_cost": mission_cost(args), "round_trip": round_trip(args)}


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (
    CONFIG, GRID, DRONES, TICKS,
    flag("--rate", type=positive_float, default=DEFAULT_RATE_HZ, help="the bridge's telemetry rate"),
    flag("--repeats", type=int, default=1, help="mission pairs without/with the bridge"),
)


def command(args) -> dict:
    """`emberswarm bench mavlink`: the ground-station bridge's cost and its command round trip."""
    return run_bench(args)
