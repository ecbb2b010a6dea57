"""The micro benchmark runs and reports what the CLI will print (tiny network, tiny time budget)."""

from __future__ import annotations

from core.config import Config, TrainConfig
from emberswarm.bench.trainer import run_bench


def test_run_bench_smoke():
    cfg = Config(train=TrainConfig(hidden=[32, 16], batch=32, replay_size=1000, learning_starts=64))
    out = run_bench(cfg, seconds=0.05)
    assert out["device"] == "cpu" and out["hidden"] == [32, 16] and out["batch"] == 32
    assert out["updates"] >= 5 and out["updates_per_s"] > 0 and out["update_ms"] > 0
    assert out["forward_drones"] == cfg.drones.count and out["forward_ms"] > 0 and out["forward_one_ms"] > 0
    assert run_bench(TrainConfig(hidden=[8], batch=4, replay_size=100, learning_starts=0),
                     seconds=0.01)["forward_drones"] == 50


def test_loop_bench_times_one_update_per_tick_beside_the_bare_update():
    from emberswarm.bench.trainer import run_loop_bench

    cfg = Config(train=TrainConfig(hidden=[32, 16], batch=32, replay_size=5000)).replace(
        world={"grid": 40}, drones={"count": 6, "base_x": 4, "base_y": 4})
    out = run_loop_bench(cfg, ticks=15, seconds=0.05)
    assert out["loop_updates"] == 15 and out["loop_ticks"] == 15  # learning from the first tick, one per tick
    assert out["loop_ms_per_update"] == 1000 * out["loop_wall_s"] / 15
    assert out["ratio_to_bench"] == out["loop_ms_per_update"] / out["bench"]["update_ms"] > 0


def test_another_arithmetic_is_timed_beside_the_reference_in_the_same_run():
    base = TrainConfig(hidden=[32, 16], batch=32, replay_size=1000, learning_starts=64, precision="fp32")
    assert "speedup_vs_reference" not in run_bench(Config(train=base), seconds=0.01)  # the reference itself
    auto = run_bench(Config(train=TrainConfig(**{**base.__dict__, "precision": "auto"})), seconds=0.01)
    assert auto["host"]["precision_asked"] == "auto"  # "auto" resolved, and compared only when it is not fp32
    assert ("speedup_vs_reference" in auto) == (auto["host"]["precision"] != "fp32")
    out = run_bench(Config(train=TrainConfig(**{**base.__dict__, "precision": "bf16", "fused_adam": True})),
                    seconds=0.01)
    assert (out["precision"], out["fused_adam"]) == ("bf16", True)
    assert out["reference_update_ms"] > 0
    assert out["speedup_vs_reference"] == out["reference_update_ms"] / out["update_ms"]
    assert out["obs_dim"] == 54  # the config's own input width (paper)
    assert run_bench(Config(train=base).replace(observation={"kind": "guided"}), seconds=0.01)["obs_dim"] == 78
