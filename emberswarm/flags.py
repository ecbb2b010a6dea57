"""Flags as data: each declared once here or in its command's module, added to parsers by :func:`add_flags`.

A command with sub-choices (``experiment WHICH``, ``bench WHAT``) gathers the flags its choices declare with
:func:`merge`: a flag two choices share must mean the same to both (type, default, choices), and its help
names each of them.  This module imports only the standard library, core's config and emberswarm.sweep (none
of them numpy), so that any command's parser can be built before numpy loads (the agent command pins BLAS
threads first).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from core.config import ConfigError
from emberswarm.sweep import DEFAULT_BATCH, EXECUTORS, Sweep


@dataclass(frozen=True)
class Flag:
    """One ``add_argument`` call: its names, its help and every other keyword argparse takes."""

    names: tuple[str, ...]
    help: str | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)

    def add_to(self, p: argparse.ArgumentParser) -> None:
        p.add_argument(*self.names, **({} if self.help is None else {"help": self.help}), **self.kwargs)


def flag(*names: str, help: str | None = None, **kwargs: Any) -> Flag:
    return Flag(names, help, kwargs)


def add_flags(p: argparse.ArgumentParser, *groups: Iterable[Flag | OneOf]) -> None:
    for group in groups:
        for f in group:
            f.add_to(p)


def merge(owners: dict[str, Sequence[Flag]], prefix: str) -> list[Flag]:
    """The flags of several sub-choices as one list, in first-declared order.  A flag declared by more than one
    has one meaning (a ConfigError names a clash) and one help naming its readers, e.g. ``"bench world, maps:
    grid side; bench experiment: the scenario's"``."""
    merged: dict[tuple[str, ...], tuple[Flag, dict[str, list[str]]]] = {}
    for owner, flags in owners.items():
        for f in flags:
            first, helps = merged.setdefault(f.names, (f, {}))
            if f.kwargs != first.kwargs:
                raise ConfigError(f"{prefix} {owner}: flag {'/'.join(f.names)} {f.kwargs} clashes with another "
                                  f"{prefix}'s {first.kwargs}")
            helps.setdefault(f.help or "", []).append(owner)
    return [Flag(f.names, "; ".join(f"{prefix} {', '.join(who)}: {text}" for text, who in helps.items() if text)
                 or None, f.kwargs) for f, helps in merged.values()]


# ---------------------------------------------------------------------------------------------- values
def csv_list(text: str, kind: Callable[[str], Any], name: str) -> list:
    """``--flag a,b,c`` as a list of ``kind``; a ConfigError naming the flag and the bad text otherwise."""
    try:
        return [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"{name} {text!r} must be a comma-separated list of "
                          f"{getattr(kind, '__name__', kind)} values") from None


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = 0.0
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return v


def view_max_px(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = -1
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0 (0 = full size), got {text!r}")
    return v


# ---------------------------------------------------------------------------------------------- shared groups
CONFIG = flag("--config", help="scenario TOML file (see docs/CONFIG.md)")
TICKS = flag("--ticks", type=int, help="ticks per episode (world.ticks)")
DRONES = flag("--drones", type=int, help="number of drones (drones.count)")
GRID = flag("--grid", type=int, help="grid side (world.grid)")
SCENARIO = (
    CONFIG, TICKS, DRONES, GRID,
    flag("--seed", type=int, help="base seed (world.seed); a distributed mission is episode 0 of it"),
    flag("--link", metavar="SPEC", help="link model and map mode, e.g. mode=gossip,loss=0.3,latency=5,up.loss=0.1 "
                                        "(the [link] section; see docs/COMMS.md)"),
)


SWEEP = (
    flag("--workers", type=int, help="parallel processes, or a local Ray's CPUs (default: all cores)"),
    flag("--executor", choices=EXECUTORS, default="local",
         help="where the jobs run: local processes, or Ray tasks (docs/DISTRIBUTED.md, Sweeps on a cluster)"),
    flag("--ray-address", metavar="HOST:PORT",
         help="--executor ray: the cluster to use (host:port, ray://host:port or auto); default: a local Ray "
              "started for this call"),
)
BATCH = flag("--batch", type=int, default=DEFAULT_BATCH,
             help=f"episodes flown at once as one stack of worlds (default {DEFAULT_BATCH}); the results are those "
                  "of one by one, bit for bit")


def sweep_of(args: argparse.Namespace) -> Sweep:
    """The sweep the SWEEP flags (and --batch, where the command has it) ask for."""
    batch = getattr(args, "batch", None)  # train's --batch is its collection's (None: the config's)
    return Sweep(args.executor, args.workers, args.ray_address, DEFAULT_BATCH if batch is None else batch)


QUIET = flag("--quiet", action="store_true", help="no progress bar")

# A Zenoh participant: the swarm's processes and the recording ones
CONNECT = flag("--connect", action="append", default=[], metavar="E",
               help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
NET = (
    CONNECT,
    flag("--listen", action="append", default=[], metavar="E",
         help="Zenoh endpoint to listen on (default: tcp/127.0.0.1:<any> in peer mode)"),
    flag("--mode", choices=("peer", "client"), default="peer", help="Zenoh session mode"),
    flag("--mission", default="default", help="mission name (key prefix ember/<mission>/)"),
    flag("--lease-ms", type=int, help="Zenoh transport lease (frozen peers detected in ~0.75x)"),
)
SYNC_MODES = ("lockstep", "realtime")
SYNC = (
    flag("--sync", choices=SYNC_MODES, default="lockstep"),
    flag("--hz", type=float, default=10.0, help="tick rate of --sync realtime"),
    flag("--deadline-ms", type=float, default=1000.0,
         help="lockstep: how long to wait for a drone's action before it holds position"),
    flag("--start-timeout", type=float, default=120.0,
         help="seconds to wait for all drones before starting with those present"),
)
# The recording commands' Zenoh flags (record, view): --mode has a second, older spelling and its own dest
CONNECTION = (
    flag("--mission", default="default", help="mission name (keys ember/<mission>/**)"),
    CONNECT,
    flag("--listen", action="append", default=[], metavar="E", help="Zenoh endpoint to listen on"),
    flag("--mode", "--zenoh-mode", dest="zenoh_mode", default="peer", choices=("peer", "client"),
         help="Zenoh session mode, as the swarm commands' --mode (--zenoh-mode: the old spelling)"),
)


@dataclass(frozen=True)
class OneOf:
    """Flags of which a command takes one at most (an argparse mutually exclusive group)."""

    flags: tuple[Flag, ...]

    def add_to(self, p: argparse.ArgumentParser) -> None:
        group = p.add_mutually_exclusive_group()
        for f in self.flags:
            f.add_to(group)


# Where a Rerun viewer goes (view, replay): a native window (default), the web viewer or an .rrd file
VIEWER = (
    OneOf((
        flag("--web", action="store_true", help="serve the Rerun web viewer (127.0.0.1 unless --bind)"),
        flag("--save", metavar="FILE.rrd", help="write a Rerun .rrd file instead of showing a viewer"))),
    flag("--port", type=int, default=9090, help="web viewer HTTP port (with --web)"),
    flag("--grpc-port", type=int, default=9876, help="Rerun gRPC port of the web viewer (with --web)"),
    flag("--bind", default="127.0.0.1", help="address the web viewer binds to (with --web)"),
)
