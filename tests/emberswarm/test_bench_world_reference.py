"""`bench world --lattice-forest`: the alternation, the binning and the ratios, with a stand-in reference
(the real LatticeForest is a checkout outside this repository)."""

from __future__ import annotations

import json
import time

import pytest

from core import config
from emberswarm.bench.world import compare_reference, lattice_forest_factory
from emberswarm.cli import main


class GrowingFire:
    """A reference whose fire grows by 40 cells an update (so its ticks land in every comparison bin) and
    whose update takes 2 us per burning cell."""

    def __init__(self, grid: int, seed: int):
        self.grid, self.seed, self.calls, self.resets = grid, seed, [], 0
        self.fires = [(0, 0)] * 16

    def update(self) -> None:
        self.calls.append(("ref", len(self.fires)))
        end = time.perf_counter() + 2e-6 * len(self.fires)
        while time.perf_counter() < end:
            pass
        self.fires = self.fires + [(0, 0)] * 40

    def reset(self) -> None:
        self.resets += 1
        self.fires = [(0, 0)] * 16


def test_reference_and_step_alternate_in_blocks_and_each_bin_holds_its_own_ticks():
    cfg = config.load(None, {"world": {"grid": 40, "ticks": 60}, "drones": {"count": 5}})
    made = []

    def make(grid, seed):
        made.append(GrowingFire(grid, seed))
        return made[-1]

    out = compare_reference(cfg, make, seed=3, repeats=2, blocks=(1, 7))
    assert [b["block"] for b in out["blocks"]] == [1, 7] and out["target_ratio"] == 10.0
    assert [(m.grid, m.seed) for m in made] == [(40, 3), (40, 4), (40, 3), (40, 4)]  # seed + repeat
    for m in made:
        assert len(m.calls) >= 60 and m.resets >= 1  # reset past the last bin (500) and sampled again
    for block in out["blocks"]:
        for run in block["repeats"]:
            assert [(b["burning_lo"], b["burning_hi"]) for b in run] == [(50, 150), (150, 300), (300, 500)]
            for b in run:
                assert b["ref_ticks"] > 0  # 16, 56, 96, ... 496: every bin
                if b["ticks"]:
                    assert b["ratio"] == pytest.approx(b["ref_ms_median"] / b["ms_median"], rel=0.02)
                else:  # a 40x40 world with few ignitions never reaches these: no ratio, not a zero
                    assert b["ratio"] is None and b["ms_median"] is None
        ratios = [b["ratio"] for run in block["repeats"] for b in run]
        assert block["target_met"] is False  # a bin without our ticks is never counted as met
        assert block["min_ratio"] == min((r for r in ratios if r is not None), default=None)


def test_lattice_forest_path_without_the_simulator_is_refused_naming_it(tmp_path):
    with pytest.raises(SystemExit, match="not-a-checkout"):
        lattice_forest_factory(tmp_path / "not-a-checkout")


def test_bench_world_with_a_reference_adds_its_section(tmp_path, capsys, monkeypatch):
    import emberswarm.bench.world as bw

    monkeypatch.setattr(bw, "lattice_forest_factory", lambda path: GrowingFire)
    assert main(["bench", "world", "--grid", "40", "--drones", "5", "--ticks", "30",
                 "--lattice-forest", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    lf = out["lattice_forest"]
    assert lf["path"] == str(tmp_path) and lf["commit"] is None and lf["ticks"] == 30
    assert [b["block"] for b in lf["blocks"]] == [1, 50] and len(lf["blocks"][0]["repeats"]) == 1
