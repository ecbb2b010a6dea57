"""The CLI pieces other programs call: benchmarks print one JSON object; the key reference is current."""

import json
from pathlib import Path

from core import config
from emberswarm.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_config_reference_in_docs_is_current():
    doc = (ROOT / "docs" / "CONFIG.md").read_text()
    assert config.reference_table() in doc, "docs/CONFIG.md is stale: regenerate with `emberswarm config --doc`"


def test_bench_world_prints_the_contract_fields(capsys):
    assert main(["bench", "world", "--grid", "40", "--drones", "5", "--ticks", "20"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("ms_per_tick_median", "sim_ticks_per_s", "copy_ms", "ratio_to_copy"):
        assert isinstance(out[key], float) and out[key] > 0
    # Both are rounded for printing, so the ratio of the printed numbers agrees to about 1 %.
    assert abs(out["ratio_to_copy"] - out["ms_per_tick_median"] / out["copy_ms"]) <= 0.02 * out["ratio_to_copy"]
    bins = out["by_burning"]  # the step per burning-cell bin: every tick in exactly one bin
    assert sum(b["ticks"] for b in bins) == 20 and all(b["ms_p90"] >= b["ms_median"] > 0 for b in bins)


def test_bench_world_batch_rates_every_size_against_the_first(capsys):
    assert main(["bench", "world", "--batch", "1,3", "--algo", "heuristic", "--grid", "40", "--drones", "4",
                 "--ticks", "15", "--repeats", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [b["batch"] for b in out["batches"]] == [1, 3] and out["algo"] == "heuristic"
    for b in out["batches"]:
        rates = b["world_ticks_per_s_all"]
        assert len(rates) == 2 and min(rates) <= b["world_ticks_per_s"] <= max(rates)
        assert b["peak_mb_per_world"] > 0 and b["stack_mb_per_world"] > 0
        assert abs(b["peak_mb_per_world"] * b["batch"] - b["peak_mb"]) <= 0.01 * b["batch"]  # both rounded
    first, second = out["batches"]
    assert first["ratio_to_baseline"] == 1.0
    assert abs(second["ratio_to_baseline"] - second["world_ticks_per_s"] / first["world_ticks_per_s"]) < 0.02
    assert out["network"] is None  # the heuristic runs no network: no ceiling
    assert main(["bench", "world", "--batch", "0,4"]) == 2
    assert "--batch '0,4'" in capsys.readouterr().err


def test_bench_world_batch_gives_the_ceiling_the_networks_products_set(capsys):
    assert main(["bench", "world", "--batch", "1,2", "--algo", "hg", "--grid", "40", "--drones", "4",
                 "--ticks", "10", "--repeats", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    net, base = out["network"], out["batches"][0]["world_ticks_per_s"]
    # HG-MADQN's RL rows (lambda = 0.5 of 4 drones) ran the network, each the shipped 78 -> 1024 -> 512 -> 8 MLP
    assert net["flop_per_row"] == 2 * (78 * 1024 + 1024 * 512 + 512 * 8) and 0 < net["rows_per_world_tick"] <= 4
    expected = net["blas_peak_gflop_per_s"] * 1e9 / (net["rows_per_world_tick"] * net["flop_per_row"])
    assert abs(net["world_ticks_per_s_ceiling"] - expected) <= 0.01 * expected
    assert abs(net["ratio_ceiling"] - net["world_ticks_per_s_ceiling"] / base) <= 0.01 * net["ratio_ceiling"]


def test_burning_bins_split_the_ticks_by_the_fire_at_their_start():
    from emberswarm.bench.world import by_burning

    bins = by_burning([0.001, 0.002, 0.003, 0.004], [10, 60, 70, 900])
    assert [(b["burning_lo"], b["burning_hi"], b["ticks"]) for b in bins] == [(0, 50, 1), (50, 150, 2), (500, None, 1)]
    assert bins[1]["ms_median"] == 2.5 and bins[2]["ms_p90"] == 4.0


def test_config_error_exits_2_and_names_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[fire]\nhumidity_pct = 150\n")
    assert main(["sim", "--algo", "none", "--config", str(bad), "--out", str(tmp_path / "r.json")]) == 2
    assert "fire.humidity_pct" in capsys.readouterr().err
