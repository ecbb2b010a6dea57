"""Processes a swarm test starts, each stopped when the test ends (whatever it asserted)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

# one BLAS thread a process (two cores run the whole swarm) and unbuffered logs (read when a test fails)
SWARM_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


@pytest.fixture
def cli():
    """``cli(*args, env=..., log=file)``: ``emberswarm <args>`` in its own process group, ``env`` over this
    process's environment and :data:`SWARM_ENV`, output to ``log``; killed at teardown if still running."""
    procs: list[subprocess.Popen] = []

    def spawn(*args: str, env: dict | None = None, log=None) -> subprocess.Popen:
        p = subprocess.Popen([sys.executable, "-m", "emberswarm.cli", *args],
                             env={**os.environ, **SWARM_ENV, **(env or {})}, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, process_group=0)
        procs.append(p)
        return p

    yield spawn
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)
