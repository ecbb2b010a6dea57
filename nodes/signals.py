"""How every process of a mission stops on a signal: SIGINT and SIGTERM set its stop event.

A node's loop watches its ``stop`` event and leaves cleanly (its runtime undeclares everything, its files are
finished).  A signal that comes when ``stop`` is already set means the clean stop takes too long for whoever
sent it: with ``second_interrupts`` it raises KeyboardInterrupt in the main thread, so the process leaves at
once (its ``with`` blocks still run their exits); without, it changes nothing (a process that must finish a
file).  Python lets only the main thread set signal handlers: elsewhere (a node run in a test's thread) none
is installed, and ``stop`` is the caller's to set.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def stop_on_signals(stop: threading.Event, *, second_interrupts: bool = True) -> Iterator[threading.Event]:
    """SIGINT/SIGTERM set ``stop`` while the block runs (then the handlers before it are back); yields ``stop``."""
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def on_signal(*_: object) -> None:  # (signum, frame)
        if second_interrupts and stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in STOP_SIGNALS}
    try:
        yield stop
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
