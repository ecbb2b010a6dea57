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


def bench_config(args: argparse.Namespace):
    """The scenario of ``--config`` with the bench's --grid, --ticks and --drones."""
    from core import config as config_mod

    return config_mod.load(args.config, {"world": {"grid": args.grid, "ticks": args.ticks},
                                         "drones": {"count": args.drones}})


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
