"""The live viewer process (``emberswarm view``): a mission in Rerun while it runs.

What is logged is recording/rerun_sink.py's (:class:`recording.rerun_sink.RerunSink`), where it goes (a
.rrd file, the web viewer, a native viewer) recording/live.py's (:class:`recording.live.RerunOutput`); this
node is the process around them: its Zenoh runtime, the liveliness token that `emberswarm run --view` waits
for before the drones join, and when to stop.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from protocol import keys
from protocol.runtime import Runtime
from recording import END_GRACE_S, viewer_token_key
from recording.live import RerunOutput
from recording.rerun_sink import RerunSink

from .signals import stop_on_signals


class ViewerNode:
    """Feeds a :class:`recording.rerun_sink.RerunSink` from ``ember/<mission>/**`` until SIGINT/SIGTERM (or
    ``stop_flag``), ``duration`` seconds or (``until_end``) the mission's last tick; :meth:`run` returns the
    sink's stats.  The Zenoh callback only queues samples (at most ``max_queue``; more are dropped and shown
    as metrics/dropped/viewer)."""

    def __init__(self, mission: str, *, connect: Sequence[str] = (), listen: Sequence[str] = (), mode: str = "peer",
                 save: str | Path | None = None, web: bool = False, port: int = 9090, grpc_port: int = 9876,
                 bind: str = "127.0.0.1", duration: float | None = None, until_end: bool = False,
                 max_queue: int = 200_000, on_ready: Callable[[RerunOutput], None] | None = None) -> None:
        self.mission = keys.check_mission(mission)
        self.connect, self.listen, self.mode = list(connect), list(listen), mode
        self.output = {"save": save, "web": web, "port": port, "grpc_port": grpc_port, "bind": bind}
        self.duration, self.until_end = duration, until_end
        self.on_ready = on_ready
        self.q: queue.Queue = queue.Queue(maxsize=max_queue)
        self.lags_ms: list[float] = []  # receive -> logged to Rerun, per sample
        self.stop_flag = threading.Event()

    def run(self) -> dict:
        t0 = time.monotonic()
        # A saved .rrd is finished like the recorder's MCAP file, not cut by a second signal; a viewer on screen
        # has nothing to lose and leaves at once.
        with stop_on_signals(self.stop_flag, second_interrupts=self.output["save"] is None), \
                RerunOutput(**self.output) as out:
            sink = RerunSink(out.rec)
            with Runtime(self.mode, self.connect, self.listen) as rt:
                self._view(rt, sink, out, t0)
            sink.close()
            stats = sink.stats()
        stats["wall_s"] = round(time.monotonic() - t0, 3)
        if self.lags_ms:  # how far behind the mission the view ran: from a sample's arrival to its log call
            lags = sorted(self.lags_ms)
            stats["lag_ms"] = {"p50": round(lags[len(lags) // 2], 1),
                               "p99": round(lags[int(0.99 * (len(lags) - 1))], 1), "max": round(lags[-1], 1)}
        return stats

    def _view(self, rt: Runtime, sink: RerunSink, out: RerunOutput, t0: float) -> None:
        """Subscribe, log what comes until the stop (``duration`` counts from ``t0``), then what is queued."""
        q = self.q

        def on_sample(sample) -> None:
            try:
                q.put_nowait((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))
            except queue.Full:
                sink.dropped += 1

        rt.declare_keys(keys.mission_concrete(self.mission))  # cheap routes, see protocol.session.declare_keys
        sub = rt.subscriber(keys.mission_all(self.mission), on_sample)
        # presence of a subscribed viewer: `emberswarm run --view` waits for it before the drones join
        token = rt.token(viewer_token_key(self.mission))
        if self.on_ready is not None:
            self.on_ready(out)
        end_at = None
        while not self.stop_flag.is_set():
            now = time.monotonic()
            if self.duration is not None and now - t0 >= self.duration:
                break
            if end_at is not None and now >= end_at:
                break
            try:
                key, payload, ns = q.get(timeout=0.1)
            except queue.Empty:
                continue
            sink.handle(key, payload, ns)
            self.lags_ms.append((time.time_ns() - ns) / 1e6)
            if self.until_end and sink.end_seen and end_at is None:
                end_at = time.monotonic() + END_GRACE_S
        rt.release(sub)
        rt.release(token)
        while True:  # what is already queued
            try:
                sink.handle(*q.get_nowait())
            except queue.Empty:
                break


def view(mission: str, *, connect=(), listen=(), mode: str = "peer", save=None, web: bool = False,
         port: int = 9090, grpc_port: int = 9876, bind: str = "127.0.0.1", duration: float | None = None,
         until_end: bool = False, max_queue: int = 200_000, on_ready=None) -> dict:
    """The ``emberswarm view`` command: :class:`ViewerNode` until SIGINT/SIGTERM, ``duration`` seconds or
    (``until_end``) the mission's last tick."""
    return ViewerNode(mission, connect=connect, listen=listen, mode=mode, save=save, web=web, port=port,
                      grpc_port=grpc_port, bind=bind, duration=duration, until_end=until_end, max_queue=max_queue,
                      on_ready=on_ready).run()
