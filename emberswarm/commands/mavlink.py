"""`emberswarm mavlink`: a mission's drones as MAVLink vehicles for ground stations (nodes/bridge.py)."""

from __future__ import annotations

import argparse
import json

from nodes.bridge import bridge
from protocol.gcs_links import DEFAULT_OUT, DEFAULT_RATE_HZ

from ..flags import NET, add_flags, flag, positive_float


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, NET, [
        flag("--out", default=DEFAULT_OUT, metavar="URL",
             help="pymavlink connection string: udpout:HOST:PORT (default: where a GCS listens), udpin:HOST:PORT, "
                  "tcpin:HOST:PORT (any number of ground stations)"),
        flag("--rate", type=positive_float, default=DEFAULT_RATE_HZ, help="telemetry intervals per second"),
        flag("--duration", type=float, help="stop after this many seconds"),
        flag("--until-end", action="store_true", help="stop after the mission's last tick"),
        flag("--status-text", action="store_true",
             help="also send the world's 'tick N: burning B, burned D' STATUSTEXT each interval")])


def run(args: argparse.Namespace) -> int:
    stats = bridge(args.mission, args.out, connect=args.connect, listen=args.listen, mode=args.mode, rate=args.rate,
                   duration=args.duration, until_end=args.until_end, lease_ms=args.lease_ms,
                   status_text=args.status_text)
    print(json.dumps(stats), flush=True)
    return 0
