"""docs/results/paper/summary.json is what the code gives today, for the shipped policies.

Regenerating the whole protocol takes ~8 minutes, so a few of its episodes (about a second each) are
flown again here and compared with the committed per-episode numbers.  The change to Eq. 4 that keeps
fields non-negative (commit 3f34c09) had changed three of the 200 episodes (hg episode 9: 3756 -> 3445
burned cells) without the committed table following; this test would have said so."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from core.config import load
from emberswarm.experiments.paper import Job, _run_jobs

SUMMARY = Path(__file__).resolve().parents[2] / "docs" / "results" / "paper" / "summary.json"


@pytest.mark.parametrize("arm, episode", [("hg", 9), ("rl", 17), ("heuristic", 3)])
def test_committed_paper_episodes_regenerate(arm, episode):
    summary = json.loads(SUMMARY.read_text())
    cfg = load(None, {"world": {"ticks": summary["config"]["world"]["ticks"]}})
    assert summary["seed"] == cfg.world.seed and summary["policy"] == summary["rl_policy"] == "default"
    lam = cfg.train.fusion_lambda if arm == "hg" else None
    job = Job(arm, arm, cfg.drones.count, lam, episode)
    ((_, record),) = _run_jobs((cfg, None, None, cfg.world.seed, (job,)))
    assert record["burned_total"] == summary["arms"][arm]["burned_total"][episode]
