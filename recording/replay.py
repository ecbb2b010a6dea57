"""``emberswarm replay FILE.mcap``: the views of ``emberswarm view`` from a recording.

Reads the raw wire channels (topics ``ember/<mission>/...``) in log-time order and feeds them to the same
:class:`~.rerun_sink.RerunSink` the live view uses; the decoded Foxglove channels are not needed.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

from mcap.reader import make_reader

from protocol import keys
from protocol.errors import ProtocolError

from .live import RerunOutput
from .rerun_sink import RerunSink


def _is_wire_topic(topic: str) -> bool:
    try:
        keys.parse(topic)
        return True
    except ProtocolError:
        return False


def wire_samples(path: str | Path) -> Iterator[tuple[str, bytes, int]]:
    """(key, payload, log time) of every recorded wire sample, in log-time order."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = None
        if summary is not None:
            topics = [c.topic for c in summary.channels.values() if _is_wire_topic(c.topic)]
        for _schema, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
            if topics is None and not _is_wire_topic(channel.topic):
                continue
            yield channel.topic, message.data, message.log_time


def replay(path: str | Path, *, save=None, web: bool = False, port: int = 9090, grpc_port: int = 9876,
           bind: str = "127.0.0.1", hold: float | None = None, on_ready=None,
           stop: threading.Event | None = None) -> dict:
    """Log the recording; with ``web``, keep serving until ``stop`` is set (the command sets it on SIGINT /
    SIGTERM) or ``hold`` seconds pass."""
    t0 = time.monotonic()
    stop = threading.Event() if stop is None else stop
    with RerunOutput(save=save, web=web, port=port, grpc_port=grpc_port, bind=bind) as out:
        sink = RerunSink(out.rec)
        for key, data, ns in wire_samples(path):
            sink.handle(key, data, ns)
            if stop.is_set():
                break
        sink.close()
        if on_ready is not None:
            on_ready(out)
        if web and not stop.is_set():
            stop.wait(hold)
        stats = sink.stats()
    stats["wall_s"] = round(time.monotonic() - t0, 3)
    return stats
