"""`emberswarm bench collect`: train's collection of B episodes at once against B = 1 and an earlier commit."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from emberswarm.cli import main

REPO = Path(__file__).resolve().parents[2]
TINY = ["--grid", "60", "--drones", "4", "--ticks", "12", "--repeats", "1"]


@pytest.mark.slow
def test_collection_rates_every_size_and_the_last_commit_collects_the_same_bits(capsys):
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", "HEAD"], capture_output=True, text=True)
    if head.returncode:
        pytest.skip("not a git checkout")
    commit = head.stdout.strip()
    assert main(["bench", "collect", "--batch", "1,3", "--against", commit, *TINY]) == 0
    out = json.loads(capsys.readouterr().out)
    first, second = out["batches"]
    assert (first["batch"], second["batch"]) == (1, 3) and out["learn"] is False
    # every acting drone of every tick of each episode gives one transition
    assert 0 < first["transitions"] <= 12 * 4 and second["transitions"] > first["transitions"]
    for b in out["batches"]:
        rates = b["transitions_per_s_all"]
        assert len(rates) == 1 and min(rates) <= b["transitions_per_s"] <= max(rates)
    assert first["ratio_to_baseline"] == 1.0
    assert second["ratio_to_baseline"] == pytest.approx(second["transitions_per_s"] / first["transitions_per_s"],
                                                        rel=0.02)
    net = out["network"]  # the ceiling the network's products set: rows it ran per transition, this machine's peak
    assert net["flop_per_row"] > 0 and 0 < net["rows_per_transition"] <= 1 and net["blas_peak_gflop_per_s"] > 0
    assert net["ratio_ceiling"] == pytest.approx(net["transitions_per_s_ceiling"] / first["transitions_per_s"],
                                                 rel=0.02)
    before = out["against"]
    assert before["commit"] == commit and len(before["transitions_per_s_all"]) == 1
    assert before["identical_at_batch_1"] is True  # the same code fills the replay buffer with the same bits
    assert before["ratio_ceiling"] == pytest.approx(net["transitions_per_s_ceiling"] / before["transitions_per_s"],
                                                    rel=0.02)
    assert before["ratio_per_batch"]["1"] == pytest.approx(first["transitions_per_s"] / before["transitions_per_s"],
                                                           rel=0.02)
    for b in out["batches"]:  # one round: its paired ratio is the ratio of its two rates
        (paired,) = before["ratio_per_batch_rounds"][str(b["batch"])]
        assert paired == pytest.approx(b["transitions_per_s_all"][0] / before["transitions_per_s_all"][0], rel=0.01)
        assert before["ratio_per_batch_paired_median"][str(b["batch"])] == paired


def test_a_bad_batch_size_names_the_flag(capsys):
    assert main(["bench", "collect", "--batch", "0"]) == 2
    assert "--batch '0'" in capsys.readouterr().err
