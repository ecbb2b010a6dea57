"""agent/ runs on drones without torch: importing it (and running a policy) must not pull torch in."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import torch

from trainer.qnet import N_ACTIONS, OBS_DIM, QNetwork, save_policy

ROOT = Path(__file__).resolve().parents[2]


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_agent_qnetwork_loads_and_acts_without_torch(tmp_path):
    torch.manual_seed(0)
    path = save_policy(QNetwork(OBS_DIM, N_ACTIONS, [32, 16]), tmp_path / "policy.safetensors")
    code = (
        "import sys, numpy as np\n"
        "import agent.qnetwork as q\n"
        f"p = q.NumpyQNetwork.load({str(path)!r})\n"
        "a = p.act(np.zeros((4, 54), np.float32), np.ones(4), np.zeros(4), 0.1)\n"
        "assert a.shape == (4,)\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    res = _run(code)
    assert res.returncode == 0, res.stderr


def test_no_module_of_agent_imports_torch():
    code = (
        "import importlib, pkgutil, sys\n"
        "import agent\n"
        "for m in pkgutil.walk_packages(agent.__path__, 'agent.'):\n"
        "    importlib.import_module(m.name)\n"
        "    assert 'torch' not in sys.modules, f'{m.name} imports torch'\n"
    )
    res = _run(code)
    assert res.returncode == 0, res.stderr
