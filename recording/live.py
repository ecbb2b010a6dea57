"""Where the Rerun logging of ``emberswarm view`` (nodes/viewer.py) and ``emberswarm replay`` goes.

Outputs: ``--save FILE.rrd`` (no viewer), ``--web`` (a ``rerun --serve-web`` child bound to 127.0.0.1 unless
``--bind`` says otherwise; the SDK's own web server listens on every interface, so it is not used), or a
native viewer (``rr.spawn``).  The child viewer is stopped with the command.
"""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from . import web_url
from .rerun_sink import blueprint, new_recording


def _rerun_exe() -> str:
    """The rerun binary itself: the venv's ``rerun`` is a Python launcher that runs it as a grandchild,
    out of reach of the death signal set below."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).with_name("rerun")
        if exe.exists():
            return str(exe)
    except ImportError:
        pass
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")


try:  # loaded here, not in the forked child
    import ctypes

    _LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None
except (OSError, ImportError):
    _LIBC = None


def _die_with_parent() -> None:
    """preexec_fn of the viewer child: SIGTERM when this process dies, even by SIGKILL (Linux).  The
    child also stays in our process group, so whoever stops our group stops it too."""
    if _LIBC is not None:
        _LIBC.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)


def wait_port(host: str, port: int, timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host, port), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.1)
    return False


class RerunOutput:
    """Where a sink's recording goes; a context manager that stops the web viewer child on exit."""

    def __init__(self, *, save: str | Path | None = None, web: bool = False, port: int = 9090,
                 grpc_port: int = 9876, bind: str = "127.0.0.1", recording_id: str | None = None) -> None:
        self.rec = new_recording(recording_id)
        self.save, self.web, self.port, self.grpc_port, self.bind = save, web, port, grpc_port, bind
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return web_url("127.0.0.1" if self.bind in ("0.0.0.0", "::") else self.bind, self.port, self.grpc_port)

    def __enter__(self) -> RerunOutput:
        bp = blueprint()
        if self.save is not None:
            Path(self.save).parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(self.save), default_blueprint=bp)
        elif self.web:
            cmd = [_rerun_exe(), "--serve-web", "--bind", self.bind, "--port", str(self.grpc_port),
                   "--web-viewer-port", str(self.port), "--server-memory-limit", "25%"]
            self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                         stderr=subprocess.DEVNULL, preexec_fn=_die_with_parent)
            host = "127.0.0.1" if self.bind in ("0.0.0.0", "::") else self.bind
            if not wait_port(host, self.grpc_port):
                self.close()
                raise RuntimeError(f"rerun --serve-web did not open port {self.grpc_port}")
            self.rec.connect_grpc(f"rerun+http://{host}:{self.grpc_port}/proxy", default_blueprint=bp)
            print(f"emberswarm: web viewer on {self.url}", file=sys.stderr, flush=True)
        else:
            self.rec.spawn(default_blueprint=bp)
        return self

    def close(self) -> None:
        try:
            self.rec.flush(timeout_sec=10.0)
        except Exception:
            pass
        try:
            self.rec.disconnect()
        except Exception:
            pass
        if self.proc is not None:
            _stop(self.proc)
        self.proc = None

    def __exit__(self, *exc) -> None:
        self.close()
