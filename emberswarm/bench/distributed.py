"""`emberswarm bench distributed`: lockstep missions of `emberswarm run` per process layout, and with
``--record`` the recorder's cost, paired against the same mission without it (docs/DISTRIBUTED.md)."""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from statistics import median
from unittest import mock

from core.config import POLICIES
from emberswarm.bench import cpu_share_pct, ticking_s
from emberswarm.bench.envelope import world_seal_ms_per_tick
from emberswarm.run import recorder_views, run_mission
from emberswarm.stats import paired_drop_pct
from protocol.envelope import ENV_BENCH_OFF
from protocol.signing import ENV_KEY, SigningKey
from recording import RECORDER_SCHEDS, RECORDER_VIEW_MODES

from ..flags import CONFIG, DRONES, GRID, TICKS, flag, view_max_px


def _bench_mission(args, k: int, record: bool, envelope: bool | None = None) -> dict:
    """One lockstep mission of ``emberswarm bench distributed`` with ``k`` drones per process; ``envelope`` True or
    False: signed with a fresh key, with or without the payload envelope (None: as the environment says)."""
    if envelope is not None:  # the mission's processes read both from the environment (restored after)
        with mock.patch.dict(os.environ, {ENV_KEY: SigningKey.generate().to_hex(),
                                          ENV_BENCH_OFF: "0" if envelope else "1"}):
            return _bench_mission(args, k, record)


    with tempfile.TemporaryDirectory(prefix="ember-bench-") as tmp:
        ns = argparse.Namespace(
            config=args.config, drones=args.drones, ticks=args.ticks, grid=args.grid, seed=0, algo=args.algo,
            train=False, drones_per_process=k, policy=None, out=tmp, mission="bench", sync="lockstep",
            hz=10.0, deadline_ms=1000.0, start_timeout=300.0, stop_timeout=5.0, timeout=900.0, quiet=True,
            bench=True, no_record=not record, view=False, record_nice=getattr(args, "record_nice", None),
            record_sched=getattr(args, "record_sched", None),
            record_view_max_px=getattr(args, "record_view_max_px", None),
            record_raw_only=getattr(args, "record_raw_only", False), record_views=getattr(args, "record_views", None))
        t0 = time.perf_counter()
        rc = run_mission(ns)
        wall = time.perf_counter() - t0
        if rc != 0:
            return {"drones_per_process": k, "error": f"run exited {rc}"}
        s = json.loads((Path(tmp) / "summary.json").read_text())
        d, timing = s["distributed"], s["timing"]
        ticks = max(s["episodes"][0]["ticks"], 1)
        agents = d.get("agent_stats", {})
        drones = max(agents.get("drones", args.drones), 1)
        row = {
            "drones_per_process": k, "processes": -(-args.drones // k),
            "ticks_per_s": round(timing["ticks_per_s"], 2), "tick_ms_p50": round(timing["tick_ms_p50"], 3),
            "tick_ms_p99": round(timing["tick_ms_p99"], 3),
            "messages_per_tick": round(d["messages"]["per_tick"], 1),
            "bytes_per_tick": round(d["bytes"]["per_tick"], 1),
            "drone_messages_per_tick": round(d["drone_traffic"]["messages_per_tick"], 1),
            "drone_bytes_per_tick": round(d["drone_traffic"]["bytes_per_tick"], 1),
            "agent_cpu_ms_per_drone_tick": round(1000 * agents.get("cpu_mission_s", 0.0) / drones / ticks, 4),
            "world_cpu_s": round(d.get("cpu_s", 0.0), 2), "missed_actions": d["missed_actions"],
            "payloads_signed": d.get("payloads_signed", False), "wall_s": round(wall, 1)}
        if record:
            row["recorder"] = _recorder_stats(Path(tmp))
        return row


def _recorder_stats(out) -> dict:
    """What the recorder of a bench mission wrote, and how long after the world's last write it finished."""
    stats: dict = {}
    log = out / "logs" / "recorder.log"
    for line in (log.read_text().splitlines() if log.exists() else []):
        if line.startswith("{"):
            stats = json.loads(line)
    mcap, final = out / "mission.mcap", out / "final.npz"
    lag = mcap.stat().st_mtime - final.stat().st_mtime if mcap.exists() and final.exists() else None
    after = stats.get("views_after") or {}
    return {"messages": stats.get("messages"), "dropped": stats.get("dropped"),
            "lag_s": None if lag is None else round(max(lag, 0.0), 2), "cpu_s": stats.get("cpu_s"),
            "recording_cpu_s": stats.get("recording_cpu_s"), "views_after_cpu_s": after.get("cpu_s")}


def bench_distributed(args) -> dict:
    """Lockstep ticks/s, p50/p99 tick time, messages/bytes per tick and CPU per drone, per layout.

    With ``--record``, each repeat runs the mission without and with the recorder (the same machine,
    minutes apart; the order alternates between repeats, so a drift of the machine's speed does not bias
    the drop), and ``record_cost`` gives the paired drop in ticks/s and the recorder's CPU share of the
    machine; the layout's other fields are the median repeat with the recorder."""
    args.algo = args.algo or "heuristic"


    layouts = [int(v) for v in str(args.layouts).split(",") if v.strip()]
    repeats = max(1, int(getattr(args, "repeats", 1) or 1))
    if getattr(args, "envelope", False):
        if args.record:
            raise SystemExit("emberswarm bench distributed: --envelope and --record each pair missions; use one")
        return _bench_envelope(args, layouts, repeats)
    out: dict = {"drones": args.drones, "ticks": args.ticks, "grid": args.grid, "algo": args.algo,
                 "record": bool(args.record), "repeats": repeats, "layouts": []}
    for k in layouts:
        runs: dict[bool, list[dict]] = {False: [], True: []}
        for i in range(repeats):
            for record in ((False, True) if i % 2 == 0 else (True, False)) if args.record else (False,):
                runs[record].append(_bench_mission(args, k, record))
        mine = runs[bool(args.record)]
        ok = [r for r in mine if "error" not in r]
        if not ok:
            out["layouts"].append(mine[0])
            continue
        row = sorted(ok, key=lambda r: r["ticks_per_s"])[len(ok) // 2]
        if args.record:
            both = [(a, b) for a, b in zip(runs[False], runs[True], strict=True)
                    if "error" not in a and "error" not in b]
            without, with_ = [a["ticks_per_s"] for a, _ in both], [b["ticks_per_s"] for _, b in both]
            pairs = list(zip(without, with_, strict=True))
            recorder_cpu = [b["recorder"].get("cpu_s") for _, b in both]
            # with the views decoded after the mission, its CPU while recording is the part the mission shares
            recording_cpu = [b["recorder"].get("recording_cpu_s") or b["recorder"].get("cpu_s") for _, b in both]
            row["record_cost"] = {
                "order": "alternating, repeat 0 without first",
                "recorder_views": recorder_views(args),
                "recorder_cpu_s": recorder_cpu,
                "recorder_recording_cpu_s": recording_cpu,
                "recorder_views_after_cpu_s": [b["recorder"].get("views_after_cpu_s") for _, b in both],
                "recorder_cpu_pct_of_machine": [cpu_share_pct(c, ticking_s(args.ticks, t))
                                                for c, t in zip(recording_cpu, with_, strict=True)],
                "ticks_per_s_without": without, "ticks_per_s_with": with_, **paired_drop_pct(without, with_),
                "drop_pct_of_medians": round(100.0 * (1.0 - median(with_) / median(without)), 1) if pairs else None}
        out["layouts"].append(row)
    return out


def _bench_envelope(args, layouts: list[int], repeats: int) -> dict:
    """Per layout, ``repeats`` pairs of signed missions without and with the payload envelope (the order
    alternating between repeats); ``envelope_cost`` is the paired drop in ticks/s."""
    out: dict = {"drones": args.drones, "ticks": args.ticks, "grid": args.grid, "algo": args.algo,
                 "envelope": True, "repeats": repeats, "layouts": []}
    for k in layouts:
        runs: dict[bool, list[dict]] = {False: [], True: []}
        for i in range(repeats):
            for env in (False, True) if i % 2 == 0 else (True, False):
                runs[env].append(_bench_mission(args, k, False, envelope=env))
        both = [(a, b) for a, b in zip(runs[False], runs[True], strict=True) if "error" not in a and "error" not in b]
        if not both:
            out["layouts"].append(runs[True][0])
            continue
        without, with_ = [a["ticks_per_s"] for a, _ in both], [b["ticks_per_s"] for _, b in both]
        row = sorted((b for _, b in both), key=lambda r: r["ticks_per_s"])[len(both) // 2]
        # the end-to-end pairs are noisy on a small machine; the world's own sealing, timed in this process on
        # payloads of this mission's size, is the envelope's share of the critical path's tick
        seal = world_seal_ms_per_tick(args.grid, args.drones)
        tick_ms = 1000.0 / median(without)
        row["envelope_cost"] = {"order": "alternating, repeat 0 without first", "ticks_per_s_without": without,
                                "ticks_per_s_with": with_, **paired_drop_pct(without, with_),
                                "payloads_signed_without": [a.get("payloads_signed") for a, _ in both],
                                "payloads_signed_with": [b.get("payloads_signed") for _, b in both],
                                "world_cpu_s_without": [a.get("world_cpu_s") for a, _ in both],
                                "world_cpu_s_with": [b.get("world_cpu_s") for _, b in both],
                                **seal, "tick_ms_without_median": round(tick_ms, 3),
                                "world_seal_pct_of_tick": round(100.0 * seal["world_seal_ms_per_tick"] / tick_ms, 2)}
        out["layouts"].append(row)
    return out


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (
    CONFIG, GRID, DRONES, TICKS,
    flag("--layouts", default="1,25", help="drones per process, comma separated (1 = one process per drone)"),
    flag("--algo", choices=POLICIES, help="policy (default heuristic)"),
    flag("--record", action="store_true", help="also record to MCAP as `run` does, against the same mission without"),
    flag("--record-nice", type=int, metavar="N", help="the recorder's nice, as `run --record-nice` (default 19)"),
    flag("--record-sched", choices=RECORDER_SCHEDS,
         help="the recorder's scheduling, as `run --record-sched` (default normal)"),
    flag("--record-view-max-px", type=view_max_px, metavar="N",
         help="the recorder's widest view, as `run --record-view-max-px`"),
    flag("--record-raw-only", action="store_true",
         help="the recorder writes the wire only, as `run --record-raw-only`"),
    flag("--record-views", choices=RECORDER_VIEW_MODES,
         help="when the recorder decodes its views, as `run --record-views`"),
    flag("--envelope", action="store_true",
         help="signed missions with the payload envelope against the same without (MAVLink signing on in both)"),
    flag("--repeats", type=int, default=1, help="missions per layout (and per with/without the recorder)"),
)


def command(args) -> dict:
    """`emberswarm bench distributed`: lockstep missions over Zenoh per process layout; the recorder's cost."""
    return bench_distributed(args)
