"""What the trainer's speed depends on, read from the host: the CPU's model and the instruction sets the update
can use, and the precision ``train.precision = "auto"`` resolves to (issue 43).

bfloat16 products pay only where the CPU has AVX-512 BF16 (or AMX-BF16) units; elsewhere torch emulates them and
an update is slower than in fp32.  So ``auto`` is bf16 on such a CPU and fp32 everywhere else (a GPU included:
its fp32 update is not what limits a run here).
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

import torch

BF16_FLAGS = ("avx512_bf16", "amx_bf16")
REPORTED_FLAGS = ("avx2", "fma", "avx512f", "avx512_vnni", *BF16_FLAGS)
CPUINFO = Path("/proc/cpuinfo")


def cpu_flags(cpuinfo: Path = CPUINFO) -> set[str]:
    """The CPU's feature flags (Linux's /proc/cpuinfo; empty where it is not readable)."""
    try:
        text = cpuinfo.read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.partition(":")[2].split())
    return set()


def cpu_model(cpuinfo: Path = CPUINFO) -> str:
    try:
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def resolve_precision(precision: str, device: torch.device, flags: set[str] | None = None) -> str:
    """``fp32`` / ``bf16`` as given; ``auto``: bf16 on a CPU with bfloat16 units, fp32 elsewhere."""
    if precision != "auto":
        return precision
    flags = cpu_flags() if flags is None else flags
    return "bf16" if device.type == "cpu" and any(f in flags for f in BF16_FLAGS) else "fp32"


def host_record(precision: str, device: torch.device) -> dict:
    """Recorded beside every training time: the CPU, its relevant flags, the threads, the resolved precision."""
    flags = cpu_flags()
    return {"cpu_model": cpu_model(), "cpu_count": os.cpu_count(),
            "flags": {f: f in flags for f in REPORTED_FLAGS}, "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(), "device": str(device),
            "precision_asked": precision, "precision": resolve_precision(precision, device, flags)}
