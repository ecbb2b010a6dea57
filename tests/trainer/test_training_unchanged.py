"""With every option of issue 24 off, training is bit for bit what it was before them.

The reference digest is of the weights that commit a15c1c8 (before the options) trained for this exact run:
`git worktree add /tmp/base a15c1c8`, then this test's run inside it, then `_digest`.  Only the weights are
compared: the policy file's metadata gained keys (init, margin)."""

from __future__ import annotations

import hashlib

from safetensors.numpy import load_file

from core.config import load
from trainer.train import train

REFERENCE = "95f99be89ff8ddb6f5652ec7e240dd47cea8a79fd5db0635d1f1ac5ddb905c73"


def _digest(path) -> str:
    arrays, h = load_file(str(path)), hashlib.sha256()
    for key in sorted(arrays):
        h.update(key.encode())
        h.update(arrays[key].tobytes())
    return h.hexdigest()


def test_training_with_the_new_options_off_equals_the_code_before_them(tmp_path):
    cfg = load("tests/small_train.toml", {"world": {"grid": 40, "ticks": 80}, "drones": {"count": 8},
                                          "train": {"episodes": 3, "eval_episodes": 1, "eval_every": 2}})
    assert (cfg.train.init, cfg.train.margin, cfg.observation.kind, cfg.reward.kind) == ("none", 0.0, "paper",
                                                                                         "paper")
    train(cfg, tmp_path, seed=2, progress=False)
    assert _digest(tmp_path / "policy.safetensors") == REFERENCE
