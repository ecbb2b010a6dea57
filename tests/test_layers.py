"""The layers the folders promise hold (pyproject.toml's import-linter contracts), and those contracts catch a
broken layer: a synthetic tree of our package names with one forbidden import each fails them."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = str(Path(sys.executable).with_name("lint-imports"))
CONTRACTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]


def _lint(cwd: Path, config: Path | None = None, pythonpath: Path | None = None) -> subprocess.CompletedProcess:
    env = None if pythonpath is None else {**os.environ, "PYTHONPATH": str(pythonpath)}
    cmd = [LINT, "--no-cache", *(["--config", str(config)] if config else [])]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=120, env=env)


def test_the_repositorys_layers_hold():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert f"{len(CONTRACTS['contracts'])} kept, 0 broken" in r.stdout


def _tree(tmp_path: Path, imports: dict[str, str]) -> Path:
    """Our package names as empty packages, ``module -> import line`` added where given."""
    src = tmp_path / "src"
    for pkg in CONTRACTS["root_packages"]:
        (src / pkg).mkdir(parents=True)
        (src / pkg / "__init__.py").write_text("")
    for c in CONTRACTS["contracts"]:  # the modules a contract names must exist
        for module in (*c.get("layers", []), *c.get("source_modules", []), *c.get("forbidden_modules", [])):
            if "." in module:
                (src / (module.replace(".", "/") + ".py")).write_text("")
    for module, line in imports.items():
        # "# other.module: line" after the import line writes that module too (an indirect import)
        line, *others = line.split("\n# ")
        for other in others:
            name, other_line = other.split(": ", 1)
            (src / (name.replace(".", "/") + ".py")).write_text(other_line + "\n")
        path = src / (module.replace(".", "/") + ".py")
        path.write_text(line + "\n")
    return src


def _config(tmp_path: Path) -> Path:
    lines = ["[importlinter]", "root_packages =\n    " + "\n    ".join(CONTRACTS["root_packages"])]
    lines += [f"{key} = {CONTRACTS[key]}" for key in ("include_external_packages", "exclude_type_checking_imports")
              if key in CONTRACTS]
    for i, c in enumerate(CONTRACTS["contracts"]):
        lines += ["", f"[importlinter:contract:{i}]", f"name = {c['name']}", f"type = {c['type']}"]
        for key in ("source_modules", "forbidden_modules", "layers"):
            if key in c:
                lines += [f"{key} =\n    " + "\n    ".join(c[key])]
        if c.get("ignore_imports"):
            lines += ["ignore_imports =\n    " + "\n    ".join(c["ignore_imports"])]
        lines += ["unmatched_ignore_imports_alerting = none"]
    cfg = tmp_path / "contracts.ini"
    cfg.write_text("\n".join(lines) + "\n")
    return cfg


@pytest.mark.parametrize("module, line", [
    ("core.config", "import world"),                  # the bottom layer reaching up
    ("protocol.codec", "from world import step"),     # the wire knowing the simulation
    ("world.bench", "import agent"),                  # the core knowing a policy
    ("world.fire", "import emberswarm"),              # the core importing the face
    ("nodes.world", "import emberswarm.simulate"),    # ... even the world's process (world.episode has the episode)
    ("agent.heuristic", "import emberswarm.simulate"),
    ("agent.policy", "from world import step"),       # a drone process loading the fire and the step
    ("comms.maps", "import world.state"),             # the link model reaching up into the simulation
    ("protocol.codec", "import comms.link"),          # the wire knowing the link model
    ("world.step", "import zenoh"),                   # the pure core doing I/O ...
    ("agent.policy", "import protocol.runtime\n# protocol.runtime: import zenoh"),  # ... or through the wire
    ("trainer.dqn", "import emberswarm"),
    ("trainer.train", "import nodes.trainer"),
    ("emberswarm.supervisor", "import emberswarm.run"),  # the process supervisor importing the mission above it
    ("emberswarm.sweep", "import emberswarm.commands.record"),  # a library module importing a command
])
def test_each_contract_catches_its_forbidden_import(tmp_path, module, line):
    src = _tree(tmp_path, {module: line})
    r = _lint(src, _config(tmp_path), pythonpath=src)
    assert r.returncode != 0 and "1 broken" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]
    clean = _lint(_tree(tmp_path / "clean", {}), _config(tmp_path), pythonpath=tmp_path / "clean" / "src")
    assert clean.returncode == 0, clean.stdout[-2000:] + clean.stderr[-2000:]


# What reads or writes a file: no module of the pure world calls one (README: world/ does no I/O).
FILE_CALLS = {"open", "read_text", "write_text", "read_bytes", "write_bytes", "savez", "savez_compressed", "save",
              "load", "loadtxt", "savetxt", "tofile", "fromfile", "mkdir", "unlink"}
FILE_MODULES = {"os", "shutil", "tempfile"}  # any call of theirs (os.replace, shutil.copy, ...)


def _file_calls(source: str) -> list[tuple[int, str]]:
    import ast

    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call):
            attr = isinstance(node.func, ast.Attribute)
            name = node.func.attr if attr else getattr(node.func, "id", None)
            if name in FILE_CALLS or (attr and getattr(node.func.value, "id", None) in FILE_MODULES):
                out.append((node.lineno, name))
    return out


def test_the_pure_world_reads_and_writes_no_file():
    calls = {str(p.relative_to(ROOT)): c for p in sorted((ROOT / "world").rglob("*.py"))
             if (c := _file_calls(p.read_text()))}
    assert not calls, calls
    assert _file_calls("import numpy as np\nnp.savez_compressed('f.npz', a=1)\n") == [(2, "savez_compressed")]
    assert _file_calls("import os\nos.replace('a', 'b')\ncfg.replace(world={})\n") == [(2, "replace")]
