"""`emberswarm record`: a mission's wire traffic into an MCAP file (nodes/recorder.py; docs/RECORDING.md)."""

from __future__ import annotations

import argparse
import json

from nodes.recorder import record
from recording.mcap_recorder import add_views, recover

from ..flags import CONNECTION, add_flags, flag, view_max_px


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, CONNECTION, [
        flag("--out", required=True, metavar="FILE.mcap", help="MCAP file to write"),
        flag("--recover", metavar="BROKEN.mcap", help="rewrite a truncated recording into --out and exit"),
        flag("--duration", type=float, default=None, help="stop after this many seconds"),
        flag("--stop-at-end", action="store_true", help="stop after the mission's last tick (EPISODE_END)"),
        flag("--raw-only", action="store_true", help="record the wire only, no decoded Foxglove views"),
        flag("--views-after", action="store_true",
             help="record the wire only while the mission runs, then add the decoded views in one pass before "
                  "exiting (the mission does not pay for them; `run` does this by default)"),
        flag("--add-views", metavar="RAW.mcap",
             help="write --out: the wire recording RAW.mcap (--raw-only, or --recover's output) with the decoded "
                  "views added, and exit"),
        flag("--nice", type=int, default=0, metavar="N",
             help="lower the recorder's CPU priority by N (0..19): it yields the CPU to the mission and catches up "
                  "when a core is idle; nothing is dropped (`run` uses 19)"),
        flag("--sched-idle", action="store_true",
             help="run under Linux's SCHED_IDLE policy: any mission thread that wakes takes the core at once "
                  "(`run --record-sched idle`)"),
        flag("--view-max-px", type=view_max_px, default=None, metavar="N",
             help="widest image / Grid view in pixels (default: foxglove_views.VIEW_MAX_PX, 512): larger grids are "
                  "shown k x k cells per pixel (block maximum); 0 = one pixel per cell. The raw snapshots always "
                  "keep every cell")])


def run(args: argparse.Namespace) -> int:
    px = {} if args.view_max_px is None else {"view_max_px": args.view_max_px}
    if args.recover and args.add_views:
        raise SystemExit("emberswarm record: --recover and --add-views are two runs (recover first)")
    if args.recover:
        stats = recover(args.recover, args.out)
    elif args.add_views:
        stats = add_views(args.add_views, args.out, **px)
    else:
        stats = record(args.mission, args.out, connect=args.connect, listen=args.listen, mode=args.zenoh_mode,
                       duration=args.duration, stop_at_end=args.stop_at_end, views=not args.raw_only,
                       nice=args.nice, sched_idle=args.sched_idle, views_after=args.views_after, **px)
    print(json.dumps(stats))
    return 0
