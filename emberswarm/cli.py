"""The `emberswarm` command line: the table of its commands.  Flags, file names and JSON fields are a contract
(scripts outside this repo call them; tests/emberswarm/cli_contract.json holds every flag): keep them, add freely.

Each command is a module that declares its flags and its handler (emberswarm/commands/__init__.py); a new
command is its module plus one line here.  Only the module of the command asked for is imported, so a command
loads what it needs and no more.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Iterable

from core.config import ConfigError

DESCRIPTION = ("EmberSwarm: drone swarms that find and put out wildfires (HG-MADQN and its baselines), in one process "
               "or distributed over Zenoh.  `emberswarm COMMAND --help` lists a command's flags; docs/CLI.md")
COMMANDS = {  # name: (its module, its line in `emberswarm --help`)
    "sim": ("emberswarm.commands.sim", "in-process simulation of E episodes, all drones vectorised"),
    "train": ("emberswarm.commands.train", "train the shared Q-network in-process (MADQN / HG-MADQN collection)"),
    "experiment": ("emberswarm.commands.experiment", "the experiments: paper (the paper's evaluation protocol), "
                   "comms, sensing, online, ablation, link-train, reward-terms"),
    "bench": ("emberswarm.commands.bench", "benchmarks that print one JSON object"),
    "router": ("emberswarm.commands.router", "a Zenoh router (for multi-host missions)"),
    "mavlink": ("emberswarm.commands.mavlink", "a mission's drones as MAVLink vehicles for ground stations (UDP/TCP)"),
    "world": ("emberswarm.commands.world", "the world server of a distributed mission"),
    "agent": ("emberswarm.commands.agent", "drone process(es): one drone, or --count K drones"),
    "trainer": ("emberswarm.commands.trainer", "online DQN trainer: transitions in, weights out"),
    "run": ("emberswarm.commands.run", "a distributed mission on this machine: world, agents (and trainer)"),
    "record": ("emberswarm.commands.record", "record a mission's wire traffic into an MCAP file"),
    "view": ("emberswarm.commands.view", "show a mission live in Rerun"),
    "replay": ("emberswarm.commands.replay", "show a recorded mission (MCAP) in Rerun"),
    "evaluate": ("emberswarm.commands.evaluate", "fly policies and recipes on a named seed set, paired against the "
                 "heuristic"),
    "config": ("emberswarm.commands.config", "print the resolved configuration (or --doc: the key reference)"),
}


def build_parser(full: Iterable[str] = tuple(COMMANDS)) -> argparse.ArgumentParser:
    """The parser with every command listed, and the flags and handler of those in ``full`` (default all)."""
    full = set(full)
    parser = argparse.ArgumentParser(prog="emberswarm", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (path, line) in COMMANDS.items():
        p = sub.add_parser(name, help=line)
        if name in full:
            module = importlib.import_module(path)
            module.add_arguments(p)
            p.set_defaults(func=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv[:1]).parse_args(argv)  # the first word names the command (no top-level flags)
    args.command_line = ["emberswarm", *argv]  # provenance (evaluate, experiments)
    from .supervisor import die_with_parent

    die_with_parent()  # children of `emberswarm run` (recorder and viewer too) must not outlive it
    episodes = getattr(args, "episodes", None)
    if episodes is not None and episodes < 1:
        print(f"emberswarm: error: --episodes = {episodes} must be >= 1", file=sys.stderr)
        return 2
    try:
        return args.func(args)
    except ConfigError as err:
        print(f"emberswarm: config error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
