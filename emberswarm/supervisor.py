"""Child processes in their own process groups, stopped together whatever happens.

`emberswarm run` (emberswarm.run) starts every process of a mission through :class:`Supervisor`: each
child runs ``python -m emberswarm.cli ROLE ...`` in its own process group with its log in
``LOGS/<name>.log`` (pids in ``LOGS/pids.json``); :meth:`Supervisor.stop` sends each group SIGTERM, then
SIGKILL after the timeout, and reaps them.  The helpers wait for a child's exit or for its liveliness token.
A child calls :func:`die_with_parent` at start, so that it never outlives `run`.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

# Every child computes on one BLAS / OpenMP thread: a mission runs many processes on few cores.
AGENT_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class Interrupted(Exception):
    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@dataclass
class Child:
    name: str
    role: str
    proc: subprocess.Popen
    log_path: Path
    args: list[str] = field(default_factory=list)
    env_extra: dict | None = None
    restarts: int = 0
    handled: bool = False  # its exit has been dealt with

    @property
    def pid(self) -> int:
        return self.proc.pid


class Supervisor:
    """Starts children in their own process groups and stops them all, whatever happens."""

    def __init__(self, logs: Path, stop_timeout: float = 5.0) -> None:
        self.logs = logs
        self.children: list[Child] = []
        self.retired: list[Child] = []  # earlier lives of restarted children
        self.stop_timeout = stop_timeout
        logs.mkdir(parents=True, exist_ok=True)

    def _popen(self, args: list[str], env_extra: dict | None, log_path: Path, mode: str) -> subprocess.Popen:
        env = dict(os.environ)
        env.update(AGENT_ENV)
        env.update(env_extra or {})
        env["EMBERSWARM_PARENT_PID"] = str(os.getpid())
        env.setdefault("PYTHONUNBUFFERED", "1")
        with log_path.open(mode) as log:
            return subprocess.Popen([sys.executable, "-m", "emberswarm.cli", *args], stdout=log,
                                    stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                    process_group=0, close_fds=True)

    def spawn(self, name: str, role: str, args: list[str], env_extra: dict | None = None) -> Child:
        log_path = self.logs / f"{name}.log"
        child = Child(name, role, self._popen(args, env_extra, log_path, "wb"), log_path, list(args), env_extra)
        self.children.append(child)
        self._write_pids()
        return child

    def respawn(self, child: Child, args: list[str] | None = None) -> Child:
        """Start a dead child again under its name (its log goes on); the old life is kept in pids.json
        as ``<name>@<life>``."""
        args = child.args if args is None else args
        with child.log_path.open("ab") as log:
            log.write(f"\n--- restarted by emberswarm run (life {child.restarts + 2}) ---\n".encode())
        new = Child(child.name, child.role, self._popen(args, child.env_extra, child.log_path, "ab"),
                    child.log_path, list(args), child.env_extra, child.restarts + 1)
        self.children[self.children.index(child)] = new
        self.retired.append(child)
        self._write_pids()
        return new

    def _write_pids(self) -> None:
        data = {f"{c.name}@{c.restarts + 1}": c.pid for c in self.retired}
        data.update({c.name: c.pid for c in self.children})
        tmp = self.logs / "pids.json.tmp"
        tmp.write_text(json.dumps(data))
        os.replace(tmp, self.logs / "pids.json")

    def _signal(self, child: Child, sig: int) -> None:
        try:
            os.killpg(child.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def stop(self, children: list[Child] | None = None, timeout: float | None = None) -> None:
        """SIGTERM every process group, wait up to ``timeout``, then SIGKILL what is left; reap all."""
        children = self.children + self.retired if children is None else children
        timeout = self.stop_timeout if timeout is None else timeout
        for c in children:
            if c.proc.poll() is None:
                self._signal(c, signal.SIGTERM)
        deadline = time.monotonic() + timeout
        for c in children:
            left = max(deadline - time.monotonic(), 0.0)
            try:
                c.proc.wait(left)
            except subprocess.TimeoutExpired:
                pass
        for c in children:
            self._signal(c, signal.SIGKILL)  # also grandchildren left in the group
            if c.proc.poll() is None:
                try:
                    c.proc.wait(5)
                except subprocess.TimeoutExpired:
                    pass


def wait_for_exits(children: list[Child], timeout: float) -> None:
    """Wait up to ``timeout`` s in all for children that end by themselves at the end of the mission."""
    end = time.monotonic() + timeout
    for c in children:
        try:
            c.proc.wait(max(end - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            pass


def wait_for_recorder(session, mission: str, recorder: Child, timeout: float, world: Child | None = None) -> None:
    """Block until a recorder's liveliness token is up (it is subscribed), or its process died."""
    from protocol import keys

    wait_for_token(session, keys.alive_viewers(mission), recorder, "recorder", timeout, world)


def wait_for_token(session, pattern: str, child, what: str, timeout: float, world: Child | None = None) -> None:
    """Block until a liveliness token matching ``pattern`` is up, or ``child``'s process (or the world:
    then the caller reports that) died."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and child.proc.poll() is None:
        if world is not None and world.proc.poll() is not None:
            return
        if any(r.ok is not None for r in session.liveliness().get(pattern, timeout=0.5)):
            return
        time.sleep(0.1)
    print(f"emberswarm run: the {what} did not come up within {timeout:.0f} s; see {child.log_path}",
          file=sys.stderr)


# ------------------------------------------------------------------ the child's side


def die_with_parent() -> None:
    """Children of `emberswarm run` follow their parent: SIGTERM when it dies, even by SIGKILL."""
    ppid = os.environ.get("EMBERSWARM_PARENT_PID")
    if not ppid or not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != int(ppid):
        sys.exit(1)  # the parent is already gone
    # SIGTERM asks for a clean stop (a recorder finishes its file); on a loaded machine that stop may
    # hang, and no SIGKILL would follow with the parent gone.  So an orphan exits ORPHAN_GRACE_S later.
    threading.Thread(target=_exit_when_orphaned, args=(int(ppid),), name="orphan-watchdog", daemon=True).start()


ORPHAN_GRACE_S = 10.0


def _exit_when_orphaned(ppid: int) -> None:
    while os.getppid() == ppid:
        time.sleep(0.5)
    time.sleep(ORPHAN_GRACE_S)
    os._exit(128 + signal.SIGTERM)
