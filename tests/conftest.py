"""Suite-wide settings, and fixtures for the processes a test starts by hand.

Property tests draw a fixed set of examples (``derandomize``): the suite passes or fails the same way on
every run and machine, so CI never depends on what Hypothesis happens to draw.  To look for new
counterexamples, run with ``HYPOTHESIS_PROFILE=explore`` (random draws, 10x the examples); pin what it
finds with ``@example``.
"""

import os
import signal
import time

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, max_examples=1000, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


# ------------------------------------------------------------------ processes a test starts by hand


class Reaper:
    """Process groups a test started: all SIGKILLed at its teardown, whatever happened."""

    def __init__(self) -> None:
        self.pids: list[int] = []

    def add(self, *pids: int | None) -> None:
        self.pids += [p for p in pids if p]

    def kill(self) -> None:
        for pid in self.pids:
            try:
                os.killpg(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


@pytest.fixture
def reaper():
    r = Reaper()
    yield r
    r.kill()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.fixture
def survivors():
    """``survivors(pids, timeout)``: polls until every pid of ``{name: pid}`` is gone or ``timeout`` s
    passed; returns those still alive (by pid, never by name)."""

    def wait(pids: dict[str, int], timeout: float) -> dict[str, int]:
        alive = dict(pids)
        deadline = time.monotonic() + timeout
        while alive:
            alive = {name: pid for name, pid in alive.items() if _alive(pid)}
            if not alive or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        return alive

    return wait


@pytest.fixture
def kernel_restored():
    """core.pheromone's kernel choice as it was before the test (tests switch it with use_kernel)."""
    from core import pheromone

    saved = list(pheromone._KERNELS)
    yield
    pheromone._KERNELS[:] = saved
