"""One spelling per setting across the commands, the old one kept as an alias (issue "One core, one tick
engine", item 6): the Zenoh session mode is --mode everywhere; the recording commands still take
--zenoh-mode; the algorithm names come from one list."""

from __future__ import annotations

import pytest

from core.config import ALGOS, POLICIES
from emberswarm.cli import build_parser


@pytest.mark.parametrize("argv", [["record", "--out", "x.mcap"], ["view"]])
@pytest.mark.parametrize("flag", ["--mode", "--zenoh-mode"])
def test_recording_commands_take_the_swarms_mode_flag_and_the_old_spelling(argv, flag):
    args = build_parser().parse_args([*argv, flag, "client"])
    assert args.zenoh_mode == "client"
    assert build_parser().parse_args(argv).zenoh_mode == "peer"


def test_every_command_offers_the_same_algorithms():
    p = build_parser()
    sub = next(a for a in p._actions if a.dest == "command" or getattr(a, "choices", None) and "sim" in a.choices)
    algo_choices = {}
    for name in ("sim", "run", "agent", "bench"):
        cmd = sub.choices[name]
        (algo,) = [a for a in cmd._actions if a.dest == "algo"]
        algo_choices[name] = tuple(algo.choices)
    assert algo_choices["sim"] == ALGOS and ALGOS == ("none", *POLICIES)
    assert algo_choices["run"] == algo_choices["agent"] == algo_choices["bench"] == POLICIES
