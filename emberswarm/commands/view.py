"""`emberswarm view`: a mission shown live in Rerun (nodes/viewer.py)."""

from __future__ import annotations

import argparse
import json

from nodes.viewer import view

from ..flags import CONNECTION, VIEWER, add_flags, flag


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, CONNECTION, VIEWER)
    add_flags(p, [flag("--duration", type=float, default=None, help="stop after this many seconds"),
                  flag("--until-end", action="store_true", help="stop after the mission's last tick")])


def run(args: argparse.Namespace) -> int:
    stats = view(args.mission, connect=args.connect, listen=args.listen, mode=args.zenoh_mode, save=args.save,
                 web=args.web, port=args.port, grpc_port=args.grpc_port, bind=args.bind, duration=args.duration,
                 until_end=args.until_end)
    print(json.dumps(stats))
    return 0
