"""`emberswarm bench WHAT`: every benchmark of the project, one module each, each printing one JSON object.

- ``world`` (:mod:`.world`): the world step (fire, both fields, drones, observations), against a reference;
  with ``--batch`` (:mod:`.batch`), world-ticks per second of batches of episodes against B = 1
- ``maps`` (:mod:`.maps`): the drones' own maps under a degraded link, compiled kernel against numpy
- ``experiment`` (:mod:`.experiment`): the paper protocol's wall time, this checkout against an earlier commit
- ``protocol`` (:mod:`.protocol`): MAVLink encode / decode / sign of the project's messages
- ``trainer`` (:mod:`.trainer`): a DQN update and the numpy forward pass; the training loop's cost per update
- ``collect`` (:mod:`.collect`): transitions per second of train's collection of B episodes at once, against
  B = 1 and (``--against``) an earlier commit's
- ``record`` (:mod:`.recording`): the MCAP recorder's throughput and its zero-drop check
- ``distributed`` (:mod:`.distributed`): lockstep missions over Zenoh per process layout; the recorder's cost
- ``mavlink`` (:mod:`.mavlink`): the ground-station bridge's cost and its command round trip
- ``envelope`` (:mod:`.envelope`): sealing and opening each payload; the online trainer with and without it

Timing lives here, not in pass/fail tests: each reports ratios against a baseline measured in the same run
where it compares.  The modules are imported only for the bench asked for (torch only for ``trainer``).
"""

from __future__ import annotations

import argparse
import json
import os

# The scenario every bench but ``experiment`` runs unless told otherwise (``experiment`` passes on only what
# was given, so that the protocol runs on its own scenario).
BENCH_SCENARIO = {"grid": 300, "drones": 50, "ticks": 300}


def batch_sizes(text: str) -> list[int]:
    """--batch 1,4,16,64: the batch sizes, the first the baseline; a ConfigError naming the flag otherwise."""
    from core.config import ConfigError

    try:
        sizes = [int(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError(f"--batch {text!r} must list batch sizes, e.g. 1,4,16,64") from None
    if not sizes or min(sizes) < 1:
        raise ConfigError(f"--batch {text!r}: every batch size must be at least 1")
    return sizes


def cmd_bench(args: argparse.Namespace) -> int:
    """Run the bench ``args.what`` with the flags of `emberswarm bench` and print its JSON object."""
    from core import config as config_mod

    if args.what != "experiment":
        for name, default in BENCH_SCENARIO.items():
            if getattr(args, name, None) is None:
                setattr(args, name, default)

    if args.what == "world":
        from .world import _git_commit, compare_reference, lattice_forest_factory, run_bench

        cfg = config_mod.load(args.config, {"world": {"grid": args.grid, "ticks": args.ticks},
                                            "drones": {"count": args.drones}})
        if args.batch:
            from .batch import run_batch_bench

            result = run_batch_bench(cfg, batch_sizes(args.batch), algo=args.algo or "hg", repeats=args.repeats,
                                     policy_path=args.policy)
        else:
            result = run_bench(cfg)
        if args.lattice_forest and not args.batch:
            result["lattice_forest"] = {
                "reference": "github.com/rhaksar/simulators LatticeForest", "path": str(args.lattice_forest),
                "commit": _git_commit(args.lattice_forest),
                **compare_reference(cfg, lattice_forest_factory(args.lattice_forest), repeats=args.repeats)}
    elif args.what == "maps":
        from .maps import run_bench

        cfg = config_mod.load(args.config, {"world": {"grid": args.grid, "ticks": args.ticks},
                                            "drones": {"count": args.drones}})
        result = run_bench(cfg, link=args.link or "loss=0.5", repeats=args.repeats)
    elif args.what == "experiment":
        from .experiment import run_bench

        flags = ["--episodes", str(args.episodes), "--workers", str(args.workers)]
        for flag, value in (("--config", args.config), ("--grid", args.grid), ("--drones", args.drones),
                            ("--ticks", args.ticks)):
            if value is not None:
                flags += [flag, str(value)]
        result = run_bench(args.against or "HEAD~1", flags, repeats=args.repeats)
    elif args.what == "protocol":
        from .protocol import run_bench

        result = run_bench()
    elif args.what == "record":
        from .recording import run_bench

        result = run_bench(messages=args.messages, zenoh=not args.no_zenoh)
    elif args.what == "trainer":
        from .trainer import run_bench, run_loop_bench

        cfg = config_mod.load(args.config)
        result = (run_loop_bench(cfg, args.loop_ticks, device=args.device) if args.loop_ticks
                  else run_bench(cfg, device=args.device))
    elif args.what == "collect":
        from .collect import run_collect_bench

        overrides = {"world": {"grid": args.grid, "ticks": args.ticks}, "drones": {"count": args.drones}}
        result = run_collect_bench(args.config, overrides, batch_sizes(args.batch or "1,4,16"),
                                   repeats=args.repeats, against=args.against)
    elif args.what == "distributed":
        from .distributed import bench_distributed

        result = bench_distributed(args)
    elif args.what == "mavlink":
        from .mavlink import run_bench

        result = run_bench(args)
    elif args.what == "envelope":
        from .envelope import run_bench

        result = run_bench(config_mod.load(args.config), repeats=args.repeats)
    else:
        raise ValueError(f"bench {args.what!r}: no such benchmark")
    print(json.dumps(result))
    return 0


def cpu_share_pct(cpu_s: float | None, seconds: float) -> float | None:
    """A helper process's CPU seconds (recorder, bridge) as a share of all the machine's cores over
    ``seconds``.  Over the mission's ticking time (ticks / ticks_per_s) it is an upper bound on what the
    helper took from a CPU-bound mission: its start-up and its wait for the first tick are charged too."""
    if cpu_s is None or not seconds > 0:
        return None
    return round(100.0 * cpu_s / (seconds * (os.cpu_count() or 1)), 2)


def ticking_s(ticks: int, ticks_per_s: float) -> float:
    """How long a mission ticked (0 when its rate is unknown)."""
    return ticks / ticks_per_s if ticks_per_s > 0 else 0.0
