"""``emberswarm record``, ``view``, ``replay`` (and ``bench record``): see docs/RECORDING.md.

Wire into emberswarm/cli.py with ``add_recording_commands(subparsers)``; each parser sets ``func``
(a function of the parsed args returning the exit code).
"""

from __future__ import annotations

import argparse
import json
import sys


def _connection(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mission", default="default", help="mission name (keys ember/<mission>/**)")
    p.add_argument("--connect", action="append", default=[], metavar="E",
                   help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--listen", action="append", default=[], metavar="E", help="Zenoh endpoint to listen on")
    p.add_argument("--mode", "--zenoh-mode", dest="zenoh_mode", default="peer", choices=("peer", "client"),
                   help="Zenoh session mode, as the swarm commands' --mode (--zenoh-mode: the old spelling)")


def view_max_px_arg(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = -1
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0 (0 = full size), got {text!r}")
    return v


def _viewer_out(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--web", action="store_true", help="serve the Rerun web viewer (127.0.0.1 unless --bind)")
    g.add_argument("--save", metavar="FILE.rrd", help="write a Rerun .rrd file instead of showing a viewer")
    p.add_argument("--port", type=int, default=9090, help="web viewer HTTP port (with --web)")
    p.add_argument("--grpc-port", type=int, default=9876, help="Rerun gRPC port of the web viewer (with --web)")
    p.add_argument("--bind", default="127.0.0.1", help="address the web viewer binds to (with --web)")


def cmd_record(args: argparse.Namespace) -> int:
    from recording.mcap_recorder import add_views, record, recover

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


def cmd_view(args: argparse.Namespace) -> int:
    from recording.live import view

    stats = view(args.mission, connect=args.connect, listen=args.listen, mode=args.zenoh_mode, save=args.save,
                 web=args.web, port=args.port, grpc_port=args.grpc_port, bind=args.bind, duration=args.duration,
                 until_end=args.until_end)
    print(json.dumps(stats))
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from recording.replay import replay

    stats = replay(args.file, save=args.save, web=args.web, port=args.port, grpc_port=args.grpc_port,
                   bind=args.bind, hold=args.duration)
    print(json.dumps(stats))
    return 0


def add_recording_commands(subparsers) -> None:
    p = subparsers.add_parser("record", help="record a mission's wire traffic into an MCAP file")
    _connection(p)
    p.add_argument("--out", required=True, metavar="FILE.mcap", help="MCAP file to write")
    p.add_argument("--recover", metavar="BROKEN.mcap", help="rewrite a truncated recording into --out and exit")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--stop-at-end", action="store_true", help="stop after the mission's last tick (EPISODE_END)")
    p.add_argument("--raw-only", action="store_true", help="record the wire only, no decoded Foxglove views")
    p.add_argument("--views-after", action="store_true",
                   help="record the wire only while the mission runs, then add the decoded views in one pass "
                        "before exiting (the mission does not pay for them; `run` does this by default)")
    p.add_argument("--add-views", metavar="RAW.mcap",
                   help="write --out: the wire recording RAW.mcap (--raw-only, or --recover's output) with the "
                        "decoded views added, and exit")
    p.add_argument("--nice", type=int, default=0, metavar="N",
                   help="lower the recorder's CPU priority by N (0..19): it yields the CPU to the mission and "
                        "catches up when a core is idle; nothing is dropped (`run` uses 19)")
    p.add_argument("--sched-idle", action="store_true",
                   help="run under Linux's SCHED_IDLE policy: any mission thread that wakes takes the core at once "
                        "(`run --record-sched idle`)")
    p.add_argument("--view-max-px", type=view_max_px_arg, default=None, metavar="N",
                   help="widest image / Grid view in pixels (default: foxglove_views.VIEW_MAX_PX, 512): larger "
                        "grids are shown k x k cells per pixel (block maximum); 0 = one pixel per cell. The raw "
                        "snapshots always keep every cell")
    p.set_defaults(func=cmd_record)

    p = subparsers.add_parser("view", help="show a mission live in Rerun")
    _connection(p)
    _viewer_out(p)
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--until-end", action="store_true", help="stop after the mission's last tick")
    p.set_defaults(func=cmd_view)

    p = subparsers.add_parser("replay", help="show a recorded mission (MCAP) in Rerun")
    p.add_argument("file", metavar="FILE.mcap")
    _viewer_out(p)
    p.add_argument("--duration", type=float, default=None, help="with --web: serve this many seconds, then exit")
    p.set_defaults(func=cmd_replay)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m emberswarm.cli_recording record ...``) until cli.py wires the commands."""
    parser = argparse.ArgumentParser(prog="emberswarm")
    sub = parser.add_subparsers(dest="command", required=True)
    add_recording_commands(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
