"""`emberswarm config`: the resolved configuration as JSON, or (``--doc``) the key reference."""

from __future__ import annotations

import argparse
import json

from core import config as config_mod

from ..flags import SCENARIO, add_flags, flag


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, SCENARIO, [flag("--doc", action="store_true")])


def run(args: argparse.Namespace) -> int:
    if args.doc:
        print(config_mod.reference_table(), end="")
    else:
        print(json.dumps(config_mod.from_args(args).to_dict(), indent=1))
    return 0
