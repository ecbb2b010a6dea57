"""With every option of issue 24 off, training is bit for bit what it was before them.

The reference is the code of commit a15c1c8 (before the options), taken from git history (`git archive`) and run
in a subprocess on this same machine.  The weights' floats depend on the machine (its BLAS kernels): the digest
this test once held (95f99be8..., both codes on the machine that wrote it) is 48e27a27... for both on an AMD
EPYC with AVX-512, so a recorded digest failed there although nothing had changed.  Only the weights are
compared: the policy file's metadata gained keys (init, margin)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
from safetensors.numpy import load_file

from core.config import load
from trainer.train import train

BEFORE = "a15c1c8"  # the last commit before issue 24's options
REPO = Path(__file__).resolve().parents[2]
OVERRIDES = {"world": {"grid": 40, "ticks": 80}, "drones": {"count": 8},
             "train": {"episodes": 3, "eval_episodes": 1, "eval_every": 2}}
SEED = 2
# The same run, written against the API of BEFORE (load, train and the policy file are unchanged since).
RUN_BEFORE = f"""
import sys
from core.config import load
from trainer.train import train
train(load("tests/small_train.toml", {OVERRIDES!r}), sys.argv[1], seed={SEED}, progress=False)
"""


def _digest(path) -> str:
    arrays, h = load_file(str(path)), hashlib.sha256()
    for key in sorted(arrays):
        h.update(key.encode())
        h.update(arrays[key].tobytes())
    return h.hexdigest()


def _weights_before(tmp_path: Path) -> Path:
    """The weights that the code of BEFORE trains for this run, here."""
    if subprocess.run(["git", "-C", str(REPO), "cat-file", "-e", f"{BEFORE}^{{commit}}"],
                      capture_output=True).returncode != 0:
        pytest.skip(f"commit {BEFORE} is not in this clone's history (a shallow clone?)")
    src, out = tmp_path / "before", tmp_path / "before_run"
    src.mkdir()
    archive = subprocess.run(["git", "-C", str(REPO), "archive", BEFORE], capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    subprocess.run([sys.executable, "-c", RUN_BEFORE, str(out)], cwd=src, check=True, timeout=300,
                   env={**os.environ, "PYTHONPATH": str(src)})
    return out / "policy.safetensors"


def test_training_with_the_new_options_off_equals_the_code_before_them(tmp_path):
    cfg = load("tests/small_train.toml", OVERRIDES)
    assert (cfg.train.init, cfg.train.margin, cfg.observation.kind, cfg.reward.kind, cfg.train.precision,
            cfg.train.fused_adam) == ("none", 0.0, "paper", "paper", "fp32", False)
    train(cfg, tmp_path / "now", seed=SEED, progress=False)
    assert _digest(tmp_path / "now" / "policy.safetensors") == _digest(_weights_before(tmp_path))
