"""train.precision = "auto" is bf16 only on a CPU with bfloat16 units, and every run records its host (issue 43)."""

import json

import torch

from core.config import load
from trainer.dqn import DQN
from trainer.host import cpu_flags, host_record, resolve_precision
from trainer.train import train

CPU = torch.device("cpu")


def test_auto_is_bf16_only_where_the_cpu_has_bf16_units(tmp_path):
    assert resolve_precision("auto", CPU, {"avx2", "avx512f", "avx512_bf16"}) == "bf16"
    assert resolve_precision("auto", CPU, {"avx2", "amx_bf16"}) == "bf16"
    assert resolve_precision("auto", CPU, {"avx2", "avx512f"}) == "fp32"
    assert resolve_precision("auto", torch.device("cuda"), {"avx512_bf16"}) == "fp32"
    assert resolve_precision("fp32", CPU, {"avx512_bf16"}) == "fp32"  # what is asked for is kept
    assert resolve_precision("bf16", CPU, set()) == "bf16"
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx512_bf16\n")
    assert cpu_flags(info) == {"fpu", "sse2", "avx512_bf16"} and cpu_flags(tmp_path / "none") == set()


def test_a_run_records_its_host_and_the_precision_it_resolved(tmp_path):
    cfg = load(None, {"world": {"grid": 40, "ticks": 10}, "drones": {"count": 4, "base_x": 4, "base_y": 4},
                      "train": {"episodes": 1, "hidden": [16], "batch": 8, "learning_starts": 16, "eval_episodes": 0}})
    assert cfg.train.precision == "auto"
    train(cfg, tmp_path, seed=1, progress=False)
    host = json.loads((tmp_path / "host.json").read_text())
    expect = resolve_precision("auto", CPU)
    assert host["precision_asked"] == "auto" and host["precision"] == expect == host_record("auto", CPU)["precision"]
    assert host["flags"]["avx512_bf16"] == ("avx512_bf16" in cpu_flags())
    assert DQN(cfg.train, obs_dim=54).precision == expect
