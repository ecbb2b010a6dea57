"""A child of `emberswarm run` exits soon after its parent died, even when it ignores the SIGTERM sent then."""

import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

CHILD = """
import signal, time
from emberswarm.supervisor import die_with_parent
die_with_parent()
signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a clean stop that hangs
print('ready', flush=True)
time.sleep(600)
"""

PARENT = """
import os, subprocess, sys, time
env = dict(os.environ, EMBERSWARM_PARENT_PID=str(os.getpid()))
child = subprocess.Popen([sys.executable, '-c', sys.argv[1]], env=env, stdout=subprocess.PIPE, text=True)
assert child.stdout.readline().strip() == 'ready'
print(child.pid, flush=True)
time.sleep(600)
"""


@pytest.mark.slow
def test_an_orphan_that_ignores_sigterm_exits_after_the_grace(reaper, survivors):
    from emberswarm.supervisor import ORPHAN_GRACE_S

    parent = subprocess.Popen([sys.executable, "-c", PARENT, CHILD], stdout=subprocess.PIPE, text=True, cwd=ROOT,
                              process_group=0)
    reaper.add(parent.pid)
    child = int(parent.stdout.readline())
    reaper.add(child)
    parent.kill()
    parent.wait(10)
    t0 = time.monotonic()
    left = survivors({"orphan": child}, ORPHAN_GRACE_S + 10)
    assert not left, f"orphan {child} still alive {ORPHAN_GRACE_S + 10} s after its parent died"
    assert time.monotonic() - t0 >= ORPHAN_GRACE_S - 1  # it had its grace to stop cleanly
