"""`emberswarm bench experiment`: the paper protocol's wall time, this checkout against an earlier commit,
in one run on this machine.

The earlier code is taken from git history (``git archive REF``: the packages, the shipped models and the
scenarios) into a temporary folder.  Each round runs ``emberswarm experiment paper`` once in either tree,
the order alternating, with the same flags; each run is a fresh process, so imports and worker start-up
count as a user would see them.  The two summary.json must agree apart from the command line that made
them (``identical``): a speed-up that changes a result is not one.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from core.config import ConfigError

from ..flags import CONFIG, DRONES, GRID, TICKS, flag

REPO = Path(__file__).resolve().parents[2]
# What `experiment paper` needs from a tree: its code, the shipped networks and the scenarios.
TREE = ("core", "world", "agent", "trainer", "protocol", "comms", "nodes", "emberswarm", "models", "scenarios",
        "pyproject.toml")


def _export(ref: str, dest: Path) -> str:
    """The tree of ``ref`` in ``dest``; returns the commit it resolved to."""
    rev = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", "--quiet", f"{ref}^{{commit}}"],
                         capture_output=True, text=True)
    if rev.returncode != 0:
        raise ConfigError(f"--against {ref!r} is not a commit of this clone")
    commit = rev.stdout.strip()
    listed = subprocess.run(["git", "-C", str(REPO), "ls-tree", "--name-only", commit], capture_output=True,
                            text=True, check=True).stdout.split()
    archive = subprocess.run(["git", "-C", str(REPO), "archive", commit, *[p for p in TREE if p in listed]],
                             capture_output=True, check=True).stdout
    dest.mkdir(parents=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return commit


def comparable(summary: dict) -> dict:
    """summary.json without what names the run rather than its results (the command line and its --out)."""
    return {k: v for k, v in summary.items() if k != "command"}


def _run(tree: Path, flags: list[str], out: Path) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "emberswarm.cli", "experiment", "paper", *flags, "--out", str(out),
                           "--quiet"], cwd=tree, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"experiment paper in {tree} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return seconds


def run_bench(against: str, flags: list[str], repeats: int = 1) -> dict:
    """Wall seconds of `experiment paper FLAGS` here and at ``against``, ``repeats`` rounds alternating."""
    if repeats < 1:
        raise ConfigError(f"--repeats {repeats} must be at least 1")
    with tempfile.TemporaryDirectory(prefix="bench-experiment-") as tmp:
        tmp = Path(tmp)
        commit = _export(against, tmp / "before")
        trees = {"this": REPO, "before": tmp / "before"}
        seconds: dict[str, list[float]] = {"this": [], "before": []}
        summaries: dict[str, list[dict]] = {"this": [], "before": []}
        for k in range(repeats):
            for name in (("before", "this") if k % 2 == 0 else ("this", "before")):
                out = tmp / f"{name}-{k}"
                seconds[name].append(_run(trees[name], flags, out))
                summaries[name].append(comparable(json.loads((out / "summary.json").read_text())))
    med = {name: float(np.median(s)) for name, s in seconds.items()}
    first = summaries["this"][0]
    return {
        "against": against, "commit": commit, "flags": flags, "repeats": repeats,
        "wall_s_this": round(med["this"], 2), "wall_s_before": round(med["before"], 2),
        "speedup": round(med["before"] / med["this"], 3),
        "identical": all(s == first for s in summaries["this"] + summaries["before"]),
        "seconds": {name: [round(s, 2) for s in v] for name, v in seconds.items()},
    }


# ---------------------------------------------------------------------------------------------- the command
FILL_SCENARIO = False  # passes on only the scenario flags given, so that the protocol runs on its own scenario
FLAGS = (
    flag("--against", metavar="REF",
         help="the earlier commit to time `experiment paper` against (git ref; default HEAD~1)"),
    flag("--episodes", type=int, default=20, help="episodes per arm"),
    flag("--workers", type=int, default=2, help="worker processes of each run"),
    CONFIG, GRID, DRONES, TICKS,
    flag("--repeats", type=int, default=1, help="timed runs of each checkout"),
)


def command(args) -> dict:
    """`emberswarm bench experiment`: the paper protocol's wall time, this checkout against an earlier one."""
    flags = ["--episodes", str(args.episodes), "--workers", str(args.workers)]
    for name, value in (("--config", args.config), ("--grid", args.grid), ("--drones", args.drones),
                        ("--ticks", args.ticks)):
        if value is not None:
            flags += [name, str(value)]
    return run_bench(args.against or "HEAD~1", flags, repeats=args.repeats)
