"""`emberswarm agent`: a drone process flying one drone, or K (nodes/agent.py).

Its parser needs no numpy: the handler pins BLAS to one thread before numpy loads (a machine runs many of
these processes side by side)."""

from __future__ import annotations

import argparse
import os
import sys

from core.config import POLICIES

from ..flags import NET, add_flags, flag


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, NET, [
        flag("--id", type=int, help="ask for this drone id (1..250); default: any free id"),
        flag("--count", type=int, help="fly K drones in this process"),
        flag("--algo", choices=POLICIES, help="policy (default: the world's --algo)"),
        flag("--policy", help="policy.safetensors for rl/hg (default: shipped model, else trainer weights)"),
        flag("--stay", action="store_true", help="wait for the next mission instead of exiting at the end"),
        flag("--batch", type=int, default=32, help="transitions per batch sent to the trainer"),
        flag("--stats", help="write this process's counters (JSON) here on exit")])


def run(args: argparse.Namespace) -> int:
    for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(k, "1")
    from nodes.agent import AgentNode
    from nodes.signals import stop_on_signals

    if args.id is not None and args.count not in (None, 1):
        print("emberswarm agent: --id and --count exclude each other", file=sys.stderr)
        return 2
    ids = [args.id] if args.id is not None else None
    agent = AgentNode(mission=args.mission, mode=args.mode, connect=args.connect, listen=args.listen, ids=ids,
                      count=args.count or 1, algo=args.algo, policy_path=args.policy, stay=args.stay,
                      batch=args.batch, lease_ms=args.lease_ms, stats_path=args.stats)
    try:
        with stop_on_signals(agent.stop_flag):
            return agent.run()
    except KeyboardInterrupt:
        return 130
    except (FileNotFoundError, TimeoutError, RuntimeError) as err:
        print(f"emberswarm agent: {err}", file=sys.stderr, flush=True)
        return 1
