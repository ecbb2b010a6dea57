"""`emberswarm evaluate`: policies and recipes flown on a named seed set, paired against the heuristic
(emberswarm/evaluate.py)."""

from __future__ import annotations

import argparse

from core.config import from_args
from core.seeds import SET_SIZES
from emberswarm.evaluate import evaluate, parse_arm, report

from ..flags import BATCH, QUIET, SCENARIO, SWEEP, add_flags, flag, sweep_of


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, [
        flag("arms", nargs="+", metavar="NAME=ALGO[:PATH][,key=value...]",
             help="an arm: ALGO of heuristic, levy, rl, hg; PATH a policy file or a recipe folder; keys lambda, mode, "
                  "threshold, alpha, epsilon (the heuristic is always flown as the reference)"),
        flag("--seed-set", required=True, choices=sorted(SET_SIZES),
             help="the seeds (core.seeds): validation (choices), final_test (the final table, once), test (spent, "
                  "history), paper"),
        flag("--episodes", type=int, help="the first N seeds of the set (default: all of them)"),
    ], SCENARIO, SWEEP, [BATCH, flag("--out", required=True, help="folder: summary.json and report.md"), QUIET])


def run(args: argparse.Namespace) -> int:
    cfg = from_args(args)
    arms = [parse_arm(t) for t in args.arms]
    summary = evaluate(cfg, arms, args.seed_set, args.episodes, args.out, sweep_of(args), not args.quiet,
                       args.command_line)
    print(report(summary), end="")
    return 0
