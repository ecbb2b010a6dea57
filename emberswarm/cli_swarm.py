"""The distributed commands of `emberswarm`: router, world, agent, trainer, run, bench distributed.

Registered by ``emberswarm.cli`` through :func:`add_swarm_commands`.  This module imports no numpy at
import time, so the agent command can pin BLAS threads (OPENBLAS_NUM_THREADS=1) before numpy loads.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading

from core.config import POLICIES
from emberswarm.cli_recording import view_max_px_arg
from protocol.gcs_links import DEFAULT_OUT as MAVLINK_OUT
from protocol.gcs_links import DEFAULT_RATE_HZ as MAVLINK_RATE_HZ
from recording import RECORDER_SCHEDS, RECORDER_VIEW_MODES

SYNC_MODES = ("lockstep", "realtime")
AGENT_ALGOS = POLICIES  # what a drone process can fly


def _on_stop(stop_flag: threading.Event) -> None:
    def handler(signum, frame):
        if stop_flag.is_set():
            raise KeyboardInterrupt
        stop_flag.set()

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, handler)


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = 0.0
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return v


def _net_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", action="append", default=[], metavar="E",
                   help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--listen", action="append", default=[], metavar="E",
                   help="Zenoh endpoint to listen on (default: tcp/127.0.0.1:<any> in peer mode)")
    p.add_argument("--mode", choices=("peer", "client"), default="peer", help="Zenoh session mode")
    p.add_argument("--mission", default="default", help="mission name (key prefix ember/<mission>/)")
    p.add_argument("--lease-ms", type=int, help="Zenoh transport lease (frozen peers detected in ~0.75x)")


def _scenario(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="scenario TOML file (see docs/CONFIG.md)")
    p.add_argument("--ticks", type=int, help="ticks per episode (world.ticks)")
    p.add_argument("--drones", type=int, help="number of drones (drones.count)")
    p.add_argument("--grid", type=int, help="grid side (world.grid)")
    p.add_argument("--seed", type=int, help="base seed (world.seed); the mission is episode 0 of it")
    p.add_argument("--link", metavar="SPEC",
                   help="link model and map mode, e.g. mode=gossip,loss=0.3,latency=5,up.loss=0.1 (the [link] "
                        "section; see docs/COMMS.md)")


def _sync_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sync", choices=SYNC_MODES, default="lockstep")
    p.add_argument("--hz", type=float, default=10.0, help="tick rate of --sync realtime")
    p.add_argument("--deadline-ms", type=float, default=1000.0,
                   help="lockstep: how long to wait for a drone's action before it holds position")
    p.add_argument("--start-timeout", type=float, default=120.0,
                   help="seconds to wait for all drones before starting with those present")


# ---------------------------------------------------------------------------------------------- commands


def cmd_router(args) -> int:
    from protocol.acl import ENV_CREDENTIALS, read_credentials
    from protocol.session import open_session

    stop = threading.Event()
    _on_stop(stop)
    listen = args.listen or ["tcp/0.0.0.0:7447"]
    creds = os.environ.get(ENV_CREDENTIALS)
    with open_session("router", args.connect, listen):
        print(f"[router] listening on {listen}", flush=True)
        if creds and read_credentials(creds):
            print(f"[router] logins of {creds}; each role puts only on its own keys (protocol/acl.py)", flush=True)
        while not stop.wait(0.5):
            pass
    return 0


def cmd_world(args) -> int:
    from agent.factory import ALGOS
    from core.config import from_args
    from emberswarm.simulate import config_for_algo
    from nodes.world import WorldNode

    if args.algo not in ALGOS:
        print(f"emberswarm world: unknown --algo {args.algo!r}", file=sys.stderr)
        return 2
    cfg = config_for_algo(from_args(args), args.algo)
    srv = WorldNode(cfg, args.algo, mission=args.mission, mode=args.mode, connect=args.connect,
                      listen=args.listen, sync=args.sync, hz=args.hz, deadline_ms=args.deadline_ms,
                      start_timeout=args.start_timeout, out=args.out, snapshot_every=args.snapshot_every,
                      lease_ms=args.lease_ms)
    _on_stop(srv.stop_flag)
    results = srv.run()
    d = results["distributed"]
    print(json.dumps({"ticks": results["episodes"][0]["ticks"],
                      "ticks_per_s": round(results["timing"]["ticks_per_s"], 2),
                      "missed_actions": d["missed_actions"], "rejected_total": d["rejected_total"],
                      "lost_drones": d["lost_drones"]}), flush=True)
    return 130 if srv.stop_flag.is_set() else 0


def cmd_agent(args) -> int:
    for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(k, "1")
    from nodes.agent import AgentNode

    if args.id is not None and args.count not in (None, 1):
        print("emberswarm agent: --id and --count exclude each other", file=sys.stderr)
        return 2
    ids = [args.id] if args.id is not None else None
    agent = AgentNode(mission=args.mission, mode=args.mode, connect=args.connect, listen=args.listen, ids=ids,
                         count=args.count or 1, algo=args.algo, policy_path=args.policy, stay=args.stay,
                         batch=args.batch, lease_ms=args.lease_ms, stats_path=args.stats)
    _on_stop(agent.stop_flag)
    try:
        return agent.run()
    except KeyboardInterrupt:
        return 130
    except (FileNotFoundError, TimeoutError, RuntimeError) as err:
        print(f"emberswarm agent: {err}", file=sys.stderr, flush=True)
        return 1


def cmd_trainer(args) -> int:
    from core import config as config_mod
    from nodes.trainer import TrainerNode

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    cfg = config_mod.load(args.config) if args.config else None
    srv = TrainerNode(args.out, cfg=cfg, mission=args.mission, mode=args.mode, connect=args.connect,
                        listen=args.listen, init_policy=args.init_policy, device=args.device,
                        checkpoint_s=args.checkpoint_s, lease_ms=args.lease_ms)
    _on_stop(srv.stop_flag)
    return srv.run()


def cmd_mavlink(args) -> int:
    from nodes.bridge import bridge

    stats = bridge(args.mission, args.out, connect=args.connect, listen=args.listen, mode=args.mode, rate=args.rate,
                   duration=args.duration, until_end=args.until_end, lease_ms=args.lease_ms,
                   status_text=args.status_text)
    print(json.dumps(stats), flush=True)
    return 0


def cmd_run(args) -> int:
    from emberswarm.run import run_mission

    return run_mission(args)


# ---------------------------------------------------------------------------------------------- bench
# (the benchmarks themselves are in emberswarm/bench/; this adds the swarm's to the parser)


def _patch_bench(sub) -> None:
    """Add ``distributed`` to the existing ``emberswarm bench`` subcommand (defined in cli.py)."""
    bench = sub.choices.get("bench")
    if bench is None:  # cli.py defines `bench` first in `emberswarm`; alone, this parser runs them itself
        from emberswarm.bench import cmd_bench

        bench = sub.add_parser("bench", help="benchmarks that print one JSON object")
        bench.add_argument("what", choices=("distributed", "mavlink", "envelope"))
        bench.set_defaults(func=cmd_bench)
    else:
        for action in bench._actions:
            if action.dest == "what" and action.choices is not None:
                action.choices = (*action.choices, "distributed", "mavlink", "envelope")
    bench.add_argument("--layouts", default="1,25",
                       help="bench distributed: drones per process, comma separated (1 = one process per drone)")
    bench.add_argument("--algo", choices=AGENT_ALGOS,
                       help="bench distributed: policy (default heuristic); bench world --batch: policy (default hg)")
    bench.add_argument("--record", action="store_true",
                       help="bench distributed: also record to MCAP as `run` does, against the same mission without")
    bench.add_argument("--record-nice", type=int, metavar="N",
                       help="bench distributed: the recorder's nice, as `run --record-nice` (default 19)")
    bench.add_argument("--record-sched", choices=RECORDER_SCHEDS,
                       help="bench distributed: the recorder's scheduling, as `run --record-sched` (default normal)")
    bench.add_argument("--record-view-max-px", type=view_max_px_arg, metavar="N",
                       help="bench distributed: the recorder's widest view, as `run --record-view-max-px`")
    bench.add_argument("--record-raw-only", action="store_true",
                       help="bench distributed: the recorder writes the wire only, as `run --record-raw-only`")
    bench.add_argument("--record-views", choices=RECORDER_VIEW_MODES,
                       help="bench distributed: when the recorder decodes its views, as `run --record-views`")
    bench.add_argument("--envelope", action="store_true",
                       help="bench distributed: signed missions with the payload envelope against the same without "
                            "(MAVLink signing on in both)")
    bench.add_argument("--repeats", type=int, default=1,
                       help="bench distributed: missions per layout (and per with/without the recorder); "
                            "bench world --lattice-forest: episodes of the comparison; "
                            "bench mavlink: mission pairs without/with the bridge; "
                            "bench maps: rounds of one episode on each kernel")
    bench.add_argument("--rate", type=_positive_float, default=MAVLINK_RATE_HZ,
                       help="bench mavlink: the bridge's telemetry rate")
    known = {a.dest for a in bench._actions}
    for flag, kw in (("--config", {}), ("--grid", {"type": int, "default": 300}),
                     ("--drones", {"type": int, "default": 50}), ("--ticks", {"type": int, "default": 300})):
        if flag.lstrip("-") not in known:
            bench.add_argument(flag, **kw)


def add_swarm_commands(sub) -> None:
    p = sub.add_parser("router", help="a Zenoh router (for multi-host missions)")
    p.add_argument("--listen", action="append", default=[], metavar="E", help="default tcp/0.0.0.0:7447")
    p.add_argument("--connect", action="append", default=[], metavar="E", help="other routers")
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("mavlink", help="a mission's drones as MAVLink vehicles for ground stations (UDP/TCP)")
    _net_flags(p)
    p.add_argument("--out", default=MAVLINK_OUT, metavar="URL",
                   help="pymavlink connection string: udpout:HOST:PORT (default: where a GCS listens), "
                        "udpin:HOST:PORT, tcpin:HOST:PORT (any number of ground stations)")
    p.add_argument("--rate", type=_positive_float, default=MAVLINK_RATE_HZ, help="telemetry intervals per second")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--until-end", action="store_true", help="stop after the mission's last tick")
    p.add_argument("--status-text", action="store_true",
                   help="also send the world's 'tick N: burning B, burned D' STATUSTEXT each interval")
    p.set_defaults(func=cmd_mavlink)

    p = sub.add_parser("world", help="the world server of a distributed mission")
    _scenario(p)
    _net_flags(p)
    _sync_flags(p)
    p.add_argument("--algo", default="heuristic", help="the algorithm the agents fly (served to them)")
    p.add_argument("--out", help="folder for summary.json (the schema of sim's results.json) and final.npz")
    p.add_argument("--snapshot-every", type=int, default=10, help="grid snapshot every N ticks (0 = never)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_world)

    p = sub.add_parser("agent", help="drone process(es): one drone, or --count K drones")
    _net_flags(p)
    p.add_argument("--id", type=int, help="ask for this drone id (1..250); default: any free id")
    p.add_argument("--count", type=int, help="fly K drones in this process")
    p.add_argument("--algo", choices=AGENT_ALGOS, help="policy (default: the world's --algo)")
    p.add_argument("--policy", help="policy.safetensors for rl/hg (default: shipped model, else trainer weights)")
    p.add_argument("--stay", action="store_true", help="wait for the next mission instead of exiting at the end")
    p.add_argument("--batch", type=int, default=32, help="transitions per batch sent to the trainer")
    p.add_argument("--stats", help="write this process's counters (JSON) here on exit")
    p.set_defaults(func=cmd_agent)

    p = sub.add_parser("trainer", help="online DQN trainer: transitions in, weights out")
    _net_flags(p)
    p.add_argument("--config", help="scenario TOML (train section), used when no world serves its config")
    p.add_argument("--out", required=True, help="folder of trainer.pt (resumed when present), policy.safetensors")
    p.add_argument("--init-policy", help="start from this policy.safetensors (fresh runs only)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=1, help="torch threads (0 = torch's default)")
    p.add_argument("--checkpoint-s", type=float, default=30.0, help="seconds between checkpoints")
    p.set_defaults(func=cmd_trainer)

    p = sub.add_parser("run", help="a distributed mission on this machine: world, agents (and trainer)")
    _scenario(p)
    p.add_argument("--algo", choices=AGENT_ALGOS, default="hg")
    p.add_argument("--train", action="store_true", help="also start a trainer; agents hot-swap its weights")
    p.add_argument("--drones-per-process", type=int, default=1, help="K drones per agent process")
    p.add_argument("--no-record", action="store_true", help="do not record the mission to DIR/mission.mcap")
    p.add_argument("--record-nice", type=int, metavar="N",
                   help="CPU priority the recorder gives up (nice 0..19; default 19): it writes in the mission's "
                        "idle time")
    p.add_argument("--record-sched", choices=RECORDER_SCHEDS,
                   help="the recorder's scheduling on top of its nice: normal (default) = nice only; idle = Linux "
                        "SCHED_IDLE too, any mission thread that wakes takes the core at once")
    p.add_argument("--record-view-max-px", type=view_max_px_arg, metavar="N",
                   help="the recorder's widest image / Grid view (record --view-max-px; default 512, 0 = full size)")
    p.add_argument("--record-raw-only", action="store_true",
                   help="the recorder writes the wire only, no decoded views (record --raw-only)")
    p.add_argument("--record-views", choices=RECORDER_VIEW_MODES,
                   help="when the recorder decodes its Foxglove views: after the mission (default; record "
                        "--views-after), or live while it runs")
    p.add_argument("--view", action="store_true", help="also serve the live Rerun web viewer on 127.0.0.1:9090")
    p.add_argument("--mavlink", metavar="URL", nargs="?", const=MAVLINK_OUT,
                   help="also bridge the drones to MAVLink ground stations (`emberswarm mavlink --out URL`; "
                        f"default {MAVLINK_OUT})")
    p.add_argument("--mavlink-rate", type=_positive_float, default=MAVLINK_RATE_HZ,
                   help="telemetry intervals per second")
    p.add_argument("--mavlink-status-text", action="store_true",
                   help="the bridge also sends the world's tick STATUSTEXT (`emberswarm mavlink --status-text`)")
    p.add_argument("--policy", help="policy.safetensors for rl/hg")
    p.add_argument("--mission", default="run")
    _sync_flags(p)
    p.add_argument("--timeout", type=float, default=0.0, help="give up after this many seconds (0 = never)")
    p.add_argument("--stop-timeout", type=float, default=5.0, help="SIGTERM -> SIGKILL grace per process")
    p.add_argument("--restart-agents", action="store_true",
                   help="start a dead agent (or trainer) process again: its drones rejoin at the base")
    p.add_argument("--max-restarts", type=int, default=5,
                   help="restarts per agent, trainer or recorder process (a recorder is always restarted)")
    p.add_argument("--out", required=True, help="folder: summary.json, final.npz, logs/")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)

    _patch_bench(sub)
