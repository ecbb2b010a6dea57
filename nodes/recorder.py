"""The recorder process (``emberswarm record``): a mission's wire traffic into an MCAP file.

The file and what goes in it are recording/mcap_recorder.py's (:class:`recording.mcap_recorder.McapRecorder`,
fed by a :class:`recording.mcap_recorder.LiveRecorder`); this node is the process around them: its CPU
priority, its Zenoh runtime (a session that stamps every sample as it arrives), the liveliness token that
`emberswarm run` waits for before the drones join, when to stop, and the views added after it stopped.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from protocol.runtime import Runtime
from recording import END_GRACE_S, viewer_token_key
from recording import foxglove_views as fv
from recording.mcap_recorder import LiveRecorder, McapRecorder, add_views

from .signals import stop_on_signals


class RecorderNode:
    """Records one mission until SIGINT/SIGTERM (or ``stop_flag``), ``duration`` seconds or, with
    ``stop_at_end``, the mission's last tick; :meth:`run` returns the recorder's stats."""

    def __init__(self, mission: str, out: str | Path, *, connect: Sequence[str] = (), listen: Sequence[str] = (),
                 mode: str = "peer", duration: float | None = None, stop_at_end: bool = False, views: bool = True,
                 nice: int = 0, sched_idle: bool = False, on_ready: Callable[[], None] | None = None,
                 view_max_px: int = fv.VIEW_MAX_PX, views_after: bool = False) -> None:
        self.mission, self.out = mission, out
        self.connect, self.listen, self.mode = list(connect), list(listen), mode
        self.duration, self.stop_at_end = duration, stop_at_end
        self.views, self.views_after, self.view_max_px = views, views_after, view_max_px
        self.nice, self.sched_idle, self.on_ready = nice, sched_idle, on_ready
        self.stop_flag = threading.Event()

    def run(self) -> dict:
        t0, cpu0 = time.monotonic(), time.process_time()
        # A second signal must not interrupt the recorder: its stop writes the backlog and closes the file, and a
        # KeyboardInterrupt there would lose what the mission sent last (a user's second Ctrl-C, or `run`'s SIGTERM
        # followed by the parent-death SIGTERM when `run` itself goes).  A stuck recorder is SIGKILLed by whoever
        # runs it, and `record --recover` keeps every complete record of its file.
        with stop_on_signals(self.stop_flag, second_interrupts=False):
            if self.nice or self.sched_idle:
                _lower_priority(self.nice, self.sched_idle)
            stats = self._record(t0)
        stats["recording_cpu_s"] = round(time.process_time() - cpu0, 3)
        if self.views and self.views_after:  # out of the signal handlers: a signal now kills the process at once
            tmp = Path(str(self.out) + ".views.tmp")
            after = stats["views_after"] = add_views(self.out, tmp, view_max_px=self.view_max_px)
            os.replace(tmp, self.out)
            stats.update(messages=after["messages"], bytes=after["bytes"], channels=after["channels"])
        stats["wall_s"] = round(time.monotonic() - t0, 3)
        stats["cpu_s"] = round(time.process_time() - cpu0, 3)  # all its threads (Zenoh's and the writer's too)
        return stats

    def _record(self, t0: float) -> dict:
        """Record from the runtime until the stop (``duration`` counts from ``t0``); the recorder's stats."""
        # timestamping: each sample is stamped as it arrives, the log time even when the writer runs behind
        with Runtime(self.mode, self.connect, self.listen, timestamping=True) as rt:
            rec = McapRecorder(self.out, self.mission, views=self.views and not self.views_after,
                               view_max_px=self.view_max_px,
                               extra_metadata={"connect": ",".join(self.connect), "pid": str(os.getpid())})
            live = LiveRecorder(rt, rec, stop_at_end=self.stop_at_end).start()
            # Presence of a subscribed recorder: `emberswarm run` waits for it before the drones join,
            # so the file holds the mission from its first message.
            rt.token(viewer_token_key(self.mission))
            if self.on_ready is not None:
                self.on_ready()
            try:
                while not self.stop_flag.is_set():
                    if self.duration is not None and time.monotonic() - t0 >= self.duration:
                        break
                    if live.ended.wait(0.1):
                        time.sleep(END_GRACE_S)
                        break
            finally:
                stats = live.stop()
        return stats


def _lower_priority(nice: int, idle: bool = False) -> None:
    """Lower the CPU priority of the whole process by ``nice``, and with ``idle`` put it under Linux's
    SCHED_IDLE policy: the threads it has (Linux schedules each thread on its own; an import may have
    started one) and, inherited, the ones it starts after, Zenoh's receive threads too.

    Why SCHED_IDLE on top of nice 19: a nice-19 thread still keeps its core for up to a wakeup granularity
    (milliseconds) when a mission thread wakes, and a lockstep tick is a chain of such wakeups; a
    SCHED_IDLE thread is preempted at once by any normal one.  docs/RECORDING.md has the measured costs."""
    target = min(os.getpriority(os.PRIO_PROCESS, 0) + int(nice), 19)
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:  # no /proc: the calling thread only
        tids = [0]
    for tid in tids:
        try:
            if nice:
                os.setpriority(os.PRIO_PROCESS, tid, target)
            if idle and hasattr(os, "SCHED_IDLE"):
                os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))
        except OSError:  # the thread has ended
            pass


def record(mission: str, out: str | Path, *, connect=(), listen=(), mode: str = "peer", duration: float | None = None,
           stop_at_end: bool = False, views: bool = True, nice: int = 0, sched_idle: bool = False, on_ready=None,
           view_max_px: int = fv.VIEW_MAX_PX, views_after: bool = False) -> dict:
    """The ``emberswarm record`` command: record until SIGINT/SIGTERM, ``duration`` or the end of the mission.

    ``views_after``: write the wire only while recording and the decoded views in one pass over the
    finished file after it stops (:func:`recording.mcap_recorder.add_views`), so the mission does not pay for
    the decoding.  A recorder killed during that pass leaves the wire-only file (and ``OUT.views.tmp``)."""
    return RecorderNode(mission, out, connect=connect, listen=listen, mode=mode, duration=duration,
                        stop_at_end=stop_at_end, views=views, nice=nice, sched_idle=sched_idle, on_ready=on_ready,
                        view_max_px=view_max_px, views_after=views_after).run()
