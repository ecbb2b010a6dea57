"""Every dotted name of the project's modules in a docstring or a comment resolves (issue 46: docstrings still
named ``agent.gossip`` after it had moved to comms/): ``protocol.gcs.GroundView`` is a module and an attribute
of it, ``drones.base_radius`` a config key.  File names (``trainer.pt``) and code examples (lines indented
in a docstring) are not names of modules."""

from __future__ import annotations

import ast
import dataclasses
import importlib
import io
import re
import tokenize
from pathlib import Path

from core.config import Config

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("world", "agent", "trainer", "protocol", "comms", "nodes", "core", "emberswarm")
NAME = re.compile(rf"(?<![\w./-])((?:{'|'.join(PACKAGES)})(?:\.[A-Za-z_]\w*)+\*?)")  # MODE_*: a prefix
FILE_SUFFIXES = {"pt", "py", "xml", "json", "jsonl", "toml", "md", "mcap", "npz", "safetensors", "txt", "log",
                 "yaml", "sh", "html", "png", "svg"}
CONFIG_KEYS = {f"{s.name}.{f.name}" for s in dataclasses.fields(Config)
               for f in dataclasses.fields(getattr(Config(), s.name))}


def resolves(name: str) -> bool:
    """A config key, or the longest importable prefix of ``name`` followed by attributes that exist (the last
    one a prefix of some attribute when it ends in ``*``)."""
    if name in CONFIG_KEYS or name.rsplit(".", 1)[1] in FILE_SUFFIXES:
        return True
    if name.endswith("*"):
        parent, prefix = name[:-1].rsplit(".", 1)
        return resolves(parent) and any(a.startswith(prefix) for a in dir(importlib.import_module(parent)))
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for attr in parts[k:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def _texts(source: str):
    """(line, text) of each docstring's prose lines and each comment."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node)
            for line in (doc or "").splitlines():
                if not line.startswith("    "):  # not a code example
                    yield getattr(node, "lineno", 1), line
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            yield tok.start[0], tok.string


def test_every_dotted_module_name_in_a_docstring_or_comment_resolves():
    bad, seen = [], 0
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            if "_generated" in path.parts:
                continue
            for line, text in _texts(path.read_text()):
                for match in NAME.finditer(text):
                    seen += 1
                    name = match.group(1)
                    if not resolves(name):
                        bad.append(f"{path.relative_to(ROOT)}:{line}: {name}")
    assert seen > 100  # the scan reads the docstrings at all
    assert not bad, "\n".join(bad)


def test_the_check_fails_on_a_name_that_moved():
    assert resolves("protocol.gcs.GroundView") and resolves("comms.gossip") and resolves("drones.base_radius")
    assert resolves("core.actions.MODE_*") and not resolves("core.actions.NOPE_*")
    assert not resolves("agent.gossip") and not resolves("protocol.gcs.NoSuchThing")
