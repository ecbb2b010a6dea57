"""The CLI is a contract (scripts outside this repo call it): every command, flag, default, type and choice of
`emberswarm`'s parsers as they were before the commands moved into modules of their own (issue 46), kept in
cli_contract.json.  New commands, flags and choices may be added; none of the recorded ones may change.

The snapshot was written from the parsers before the move (`python tests/emberswarm/test_cli_contract.py
--write`); rewrite it only to add to the contract, never to change it."""

from __future__ import annotations

import argparse
import copy
import json
import subprocess
import sys
from pathlib import Path

SNAPSHOT = Path(__file__).with_name("cli_contract.json")


def _kind(value: object) -> object:
    """A default or const as JSON can hold it (a type or function by its name)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return [_kind(v) for v in value]
    return getattr(value, "__name__", type(value).__name__)


PROBES = ("2", "0.5", "0", "-1", "x")  # what a flag's own converter makes of these is its type


def _type(convert: object) -> object:
    """A builtin type by its name; a converter of the project's by what it returns or refuses for PROBES."""
    if convert is None or convert in (int, float, str):
        return _kind(convert)
    seen = {}
    for text in PROBES:
        try:
            seen[text] = convert(text)
        except (ValueError, argparse.ArgumentTypeError):
            seen[text] = "refused"
    return seen


def _action(a: argparse.Action) -> dict:
    return {"option_strings": list(a.option_strings), "dest": a.dest, "action": type(a).__name__,
            "default": _kind(a.default), "type": _type(a.type), "nargs": a.nargs, "const": _kind(a.const),
            "required": a.required, "choices": None if a.choices is None else [str(c) for c in a.choices],
            "metavar": _kind(a.metavar)}


def snapshot(parser: argparse.ArgumentParser) -> dict:
    """{command: {flag or positional dest: its attributes}} of every subcommand of ``parser``."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))  # reading, not editing
    commands = {}
    for name, p in sub.choices.items():
        actions = {}
        for a in p._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            actions[a.option_strings[0] if a.option_strings else a.dest] = _action(a)
        commands[name] = {"actions": actions, "defaults": {k: _kind(v) for k, v in sorted(p._defaults.items())
                                                           if k != "func"}}
    return commands


def _current() -> dict:
    from emberswarm.cli import build_parser

    return snapshot(build_parser())


def differences(before: dict, now: dict) -> list[str]:
    """What of the recorded contract ``before`` the parsers ``now`` lost or changed (additions are allowed)."""
    problems = []
    for command, recorded in before.items():
        if command not in now:
            problems.append(f"command {command!r} is gone")
            continue
        for flag, attrs in recorded["actions"].items():
            got = now[command]["actions"].get(flag)
            if got is None:
                problems.append(f"{command} {flag}: gone")
                continue
            for key, value in attrs.items():
                if key == "choices" and value is not None and got["choices"] is not None:
                    if missing := [c for c in value if c not in got["choices"]]:  # new choices may be added
                        problems.append(f"{command} {flag}: choices {missing} gone")
                elif got[key] != value:
                    problems.append(f"{command} {flag}: {key} {value!r} -> {got[key]!r}")
        for key, value in recorded["defaults"].items():
            if now[command]["defaults"].get(key) != value:
                problems.append(f"{command}: set_defaults {key} {value!r} -> {now[command]['defaults'].get(key)!r}")
    return problems


def test_every_recorded_command_and_flag_is_unchanged() -> None:
    problems = differences(json.loads(SNAPSHOT.read_text()), _current())
    assert not problems, "\n".join(problems)


def test_the_comparison_finds_a_change_and_allows_an_addition() -> None:
    before = json.loads(SNAPSHOT.read_text())
    now = copy.deepcopy(before)
    now["sim"]["actions"]["--new-flag"] = dict(now["sim"]["actions"]["--episodes"], dest="new_flag")
    now["bench"]["actions"]["what"]["choices"].append("new-bench")
    assert differences(before, now) == []
    now["sim"]["actions"]["--episodes"]["default"] = 2
    del now["train"]["actions"]["--seeds"]
    now["bench"]["actions"]["what"]["choices"].remove("world")
    assert set(differences(before, now)) == {"sim --episodes: default 1 -> 2", "train --seeds: gone",
                                             "bench what: choices ['world'] gone"}


def test_every_command_has_a_handler() -> None:
    from emberswarm.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert all(callable(p.get_default("func")) for p in sub.choices.values())


def test_the_agent_command_loads_no_numpy_before_it_pins_blas() -> None:
    """`emberswarm agent` builds its parser (and the list of every command) without numpy, zenoh or torch: its
    handler sets OPENBLAS_NUM_THREADS=1 first, which numpy reads only when it loads."""
    code = ("import sys; from emberswarm.cli import build_parser; build_parser(['agent']).parse_args(['agent']); "
            "print(sorted(m for m in ('numpy', 'zenoh', 'torch') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "[]", out.stdout


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    SNAPSHOT.write_text(json.dumps(_current(), indent=1, sort_keys=True) + "\n")
