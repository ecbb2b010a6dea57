"""`emberswarm replay`: a recorded mission (MCAP) shown in Rerun (recording/replay.py)."""

from __future__ import annotations

import argparse
import json
import threading

from nodes.signals import stop_on_signals
from recording.replay import replay

from ..flags import VIEWER, add_flags, flag


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE.mcap")
    add_flags(p, VIEWER)
    add_flags(p, [flag("--duration", type=float, default=None, help="with --web: serve this many seconds, then exit")])


def run(args: argparse.Namespace) -> int:
    # as the viewer's: a second signal leaves at once, unless an .rrd file is being written
    with stop_on_signals(threading.Event(), second_interrupts=args.save is None) as stop:
        stats = replay(args.file, save=args.save, web=args.web, port=args.port, grpc_port=args.grpc_port,
                       bind=args.bind, hold=args.duration, stop=stop)
    print(json.dumps(stats))
    return 0
