"""`emberswarm world`: the world server of a distributed mission (nodes/world.py)."""

from __future__ import annotations

import argparse
import json
import sys

from agent.factory import ALGOS
from core.config import from_args
from emberswarm.simulate import config_for_algo
from nodes.signals import stop_on_signals
from nodes.world import WorldNode

from ..flags import NET, SCENARIO, SYNC, add_flags, flag


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, SCENARIO, NET, SYNC, [
        flag("--algo", default="heuristic", help="the algorithm the agents fly (served to them)"),
        flag("--out", help="folder for summary.json (the schema of sim's results.json) and final.npz"),
        flag("--snapshot-every", type=int, default=10, help="grid snapshot every N ticks (0 = never)"),
        flag("--quiet", action="store_true")])


def run(args: argparse.Namespace) -> int:
    if args.algo not in ALGOS:
        print(f"emberswarm world: unknown --algo {args.algo!r}", file=sys.stderr)
        return 2
    cfg = config_for_algo(from_args(args), args.algo)
    srv = WorldNode(cfg, args.algo, mission=args.mission, mode=args.mode, connect=args.connect, listen=args.listen,
                    sync=args.sync, hz=args.hz, deadline_ms=args.deadline_ms, start_timeout=args.start_timeout,
                    out=args.out, snapshot_every=args.snapshot_every, lease_ms=args.lease_ms)
    with stop_on_signals(srv.stop_flag):
        results = srv.run()
    d = results["distributed"]
    print(json.dumps({"ticks": results["episodes"][0]["ticks"],
                      "ticks_per_s": round(results["timing"]["ticks_per_s"], 2),
                      "missed_actions": d["missed_actions"], "rejected_total": d["rejected_total"],
                      "lost_drones": d["lost_drones"]}), flush=True)
    return 130 if srv.stop_flag.is_set() else 0
