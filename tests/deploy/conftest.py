"""The deploy tests' images are built in the background while the rest of the suite runs.

A cold machine needs minutes of mostly download and disk work to build the images (the Debian base image,
emberswarm:latest, and emberswarm:train with torch's GBs).  So the deploy tests run last, and when the
collected tests need an image, ``deploy/build.sh --if-changed`` (then ``--train --if-changed``) starts as
soon as collection is done, at the lowest CPU and I/O priority (its Docker build steps get the smallest
CPU share, ``BUILD_CPU_SHARES``), so it takes only what the other tests leave idle.  The ``image`` and
``train_image`` fixtures wait for their step; on a warm machine each step is a 6 s "up to date" check.
The build is stopped (its process group killed) when the session ends, whatever happened.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "deploy" / "build.sh"
LOW_PRIORITY = ["ionice", "-c", "3", "nice", "-n", "19"]
CPU_SHARES = "2"  # of Docker's default 1024: build steps run on what the tests leave idle
STEP_TIMEOUT_S = 3000.0
STEPS = {"core": ["--if-changed"], "train": ["--train", "--if-changed"]}


class BackgroundBuild:
    """Runs the build steps one after the other in a thread; ``wait(step)`` returns that step's result."""

    def __init__(self, steps: list[str], log_dir: Path) -> None:
        self.steps = steps
        self.log_dir = log_dir
        self.results: dict[str, dict] = {}
        self._done = {s: threading.Event() for s in steps}
        self._proc: subprocess.Popen | None = None
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name="deploy-build", daemon=True)

    def start(self) -> BackgroundBuild:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        prefix = LOW_PRIORITY if all(_have(c) for c in ("ionice", "nice")) else []
        env = dict(os.environ, BUILD_CPU_SHARES=CPU_SHARES)
        for step in self.steps:
            log = self.log_dir / f"build-{step}.log"
            t0 = time.monotonic()
            rc: int | None = None
            if not self._stopped:
                with open(log, "w") as f:
                    self._proc = subprocess.Popen([*prefix, str(BUILD), *STEPS[step]], cwd=ROOT, env=env, stdout=f,
                                                  stderr=subprocess.STDOUT, start_new_session=True)
                    try:
                        rc = self._proc.wait(STEP_TIMEOUT_S)
                    except subprocess.TimeoutExpired:
                        _kill_group(self._proc)
                        rc = None
            self.results[step] = {"rc": rc, "seconds": time.monotonic() - t0, "log": log}
            self._done[step].set()

    def wait(self, step: str) -> dict:
        self._done[step].wait()
        return self.results[step]

    def stop(self) -> None:
        self._stopped = True
        if self._proc is not None and self._proc.poll() is None:
            _kill_group(self._proc)
        self._thread.join(30)


def _have(cmd: str) -> bool:
    from shutil import which

    return which(cmd) is not None


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait()


_BUILD: BackgroundBuild | None = None


def _is_deploy(item: pytest.Item) -> bool:
    return Path(str(item.path)).is_relative_to(Path(__file__).parent)


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=_is_deploy)  # stable: the deploy tests keep their order, after all the others


def pytest_collection_finish(session: pytest.Session) -> None:
    global _BUILD
    needs = [it for it in session.items if _is_deploy(it)]
    steps = [s for s, fixture in (("core", "image"), ("train", "train_image"))
             if any(fixture in getattr(it, "fixturenames", ()) for it in needs)]
    if not steps or session.config.option.collectonly or not _engine_up():
        return
    _BUILD = BackgroundBuild(steps, ROOT / "runs" / "test-build").start()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if _BUILD is not None:
        _BUILD.stop()


def _engine_up() -> bool:
    if not _have("docker"):
        return False
    return subprocess.run(["docker", "info", "--format", "{{.ServerVersion}}"], capture_output=True).returncode == 0


@pytest.fixture(scope="session")
def background_build():
    """``wait(step)``: the background build's result of ``step`` ("core", "train"), or None when none ran."""

    def wait(step: str) -> dict | None:
        if _BUILD is None or step not in _BUILD.steps:
            return None
        return _BUILD.wait(step)

    return wait
