"""`emberswarm run`'s closing table for a person: the mission's burned cells per interval and success beside the
heuristic on the same fire, what success means; the heuristic's row is `sim --algo heuristic` of that seed."""

from __future__ import annotations

from core.config import load
from emberswarm import run_report
from emberswarm.simulate import run


def _results(algo: str, burned: list[int], success: bool) -> dict:
    return {"algo": algo, "episodes": [{"burned_per_interval": burned, "burned_total": sum(burned),
                                        "success": success}]}


def test_the_table_has_each_interval_the_totals_and_what_success_means():
    cfg = load(None, {"world": {"ticks": 250, "grid": 100, "seed": 3}, "drones": {"count": 5}})
    text = run_report.table(_results("hg", [10, 20, 5], False), cfg, {"burned_per_interval": [9, 30, 1],
                                                                     "burned_total": 40, "success": True}, "r/s.json")
    lines = text.splitlines()
    assert lines[0] == "emberswarm run: hg on seed 3: 5 drones, 250 ticks, 100x100 cells"
    assert lines[1].split()[-5:] == ["0-100", "100-200", "200-250", "total", "success"]
    assert lines[2].split()[-5:] == ["10", "20", "5", "35", "no"]
    assert lines[3].startswith("heuristic (sim, same fire)") and lines[3].split()[-5:] == ["9", "30", "1", "40", "yes"]
    assert "fewer than 500 cells burned" in lines[4] and "5% of the map's 10000 cells" in lines[4]
    assert lines[4].endswith("r/s.json")
    alone = run_report.table(_results("heuristic", [1, 2, 3], True), cfg, None, "s.json").splitlines()
    assert len(alone) == 4 and not any(ln.startswith("heuristic (sim") for ln in alone)


def test_the_heuristic_row_is_sim_of_the_same_seed():
    cfg = load(None, {"world": {"ticks": 60, "grid": 40, "seed": 7}, "drones": {"count": 3}})
    from agent.factory import make_policy

    results, _ = run(cfg, "heuristic", make_policy("heuristic", cfg), 1, 7)
    assert run_report.heuristic_episode(cfg) == results["episodes"][0]
