"""`emberswarm experiment WHICH`: the experiments, one module each; this is their table.

Each module declares ``FLAGS`` (its own flags: merged into this parser, a shared one named for each that reads
it) and ``command(cfg, args) -> dict`` (it runs and returns the JSON object printed).  A new experiment is its
module plus one line here.
"""

from __future__ import annotations

import argparse
import importlib
import json

from core import config as config_mod

from ..flags import BATCH, QUIET, SCENARIO, SWEEP, add_flags, flag, merge

EXPERIMENTS = {
    "paper": "emberswarm.experiments.paper",  # the paper's evaluation protocol
    "comms": "emberswarm.experiments.comms",  # the link study
    "sensing": "emberswarm.experiments.sensing",  # the seen footprint calibrated on Fig. 7
    "online": "emberswarm.experiments.online",  # the distributed trainer's learning curve
    "ablation": "emberswarm.experiments.ablation",  # each of our choices against the paper's reading
    "link-train": "emberswarm.experiments.link_train",  # policies trained under a link, flown under it
    "reward-terms": "emberswarm.experiments.reward_terms",  # each policy's return split into the reward's terms
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("which", choices=tuple(EXPERIMENTS))
    own = {name: importlib.import_module(path).FLAGS for name, path in EXPERIMENTS.items()}
    add_flags(p, merge(own, "experiment"), SCENARIO, SWEEP, [BATCH, flag("--out", required=True), QUIET])


def run(args: argparse.Namespace) -> int:
    cfg = config_mod.from_args(args)
    print(json.dumps(importlib.import_module(EXPERIMENTS[args.which]).command(cfg, args)))
    return 0
