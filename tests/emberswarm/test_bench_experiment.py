"""`emberswarm bench experiment`: the protocol here against a commit from git history, in one run."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from core.config import ConfigError
from emberswarm.bench.experiment import comparable, run_bench

REPO = Path(__file__).resolve().parents[2]
TINY = ["--episodes", "1", "--workers", "1", "--grid", "60", "--drones", "4", "--ticks", "20"]


def test_an_unknown_commit_is_named():
    with pytest.raises(ConfigError, match="--against 'no-such-ref'"):
        run_bench("no-such-ref", TINY)


def test_only_the_command_line_is_left_out_of_the_comparison():
    summary = {"command": ["emberswarm", "--out", "/tmp/a"], "arms": {"hg": {"burned": [1, 2]}}, "seed": 0}
    assert comparable(summary) == {"arms": {"hg": {"burned": [1, 2]}}, "seed": 0}


@pytest.mark.slow
def test_the_protocol_at_the_last_commit_is_timed_beside_this_one():
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", "HEAD"], capture_output=True, text=True)
    if head.returncode:
        pytest.skip("not a git checkout")
    commit = head.stdout.strip()  # a fixed commit: HEAD may move while the test runs
    out = run_bench(commit, TINY, repeats=1)
    assert out["commit"] == commit
    assert len(out["seconds"]["this"]) == len(out["seconds"]["before"]) == 1
    assert out["speedup"] == pytest.approx(out["wall_s_before"] / out["wall_s_this"], rel=0.01)
    assert out["identical"] is True  # the protocol's results do not depend on which tree ran them
