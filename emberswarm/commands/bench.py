"""`emberswarm bench WHAT`: the benchmarks, one module each in emberswarm/bench/; this is their table.

Each module declares ``FLAGS`` (merged into this parser; a flag two benches read means the same to both) and
``command(args) -> dict`` (the one JSON object printed).  Every bench but those that set ``FILL_SCENARIO =
False`` runs on emberswarm.bench.BENCH_SCENARIO where --grid, --drones or --ticks is not given.  A new bench
is its module plus one line here.
"""

from __future__ import annotations

import argparse
import importlib
import json

from emberswarm.bench import BENCH_SCENARIO

from ..flags import add_flags, merge

BENCHES = {
    "world": "emberswarm.bench.world",  # the world step against a reference; --batch: batches of worlds
    "maps": "emberswarm.bench.maps",  # the drones' own maps, compiled kernel against numpy
    "experiment": "emberswarm.bench.experiment",  # the paper protocol's wall time against an earlier commit
    "protocol": "emberswarm.bench.protocol",  # MAVLink encode / decode / sign
    "trainer": "emberswarm.bench.trainer",  # a DQN update, the numpy forward pass, the training loop
    "record": "emberswarm.bench.recording",  # the MCAP recorder's throughput and zero-drop check
    "collect": "emberswarm.bench.collect",  # train's collection of B episodes at once
    "distributed": "emberswarm.bench.distributed",  # lockstep missions over Zenoh per process layout
    "mavlink": "emberswarm.bench.mavlink",  # the ground-station bridge's cost and command round trip
    "envelope": "emberswarm.bench.envelope",  # sealing and opening each payload; the trainer with and without
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", choices=tuple(BENCHES))
    add_flags(p, merge({name: importlib.import_module(path).FLAGS for name, path in BENCHES.items()}, "bench"))


def run(args: argparse.Namespace) -> int:
    bench = importlib.import_module(BENCHES[args.what])
    if getattr(bench, "FILL_SCENARIO", True):
        for name, default in BENCH_SCENARIO.items():
            if getattr(args, name) is None:
                setattr(args, name, default)
    print(json.dumps(bench.command(args)))
    return 0
