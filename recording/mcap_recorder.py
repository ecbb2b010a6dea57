"""Record a mission's wire traffic (``ember/<mission>/**``) into an MCAP file, and recover truncated ones.

What goes in (docs/RECORDING.md has the full table):

* every sample exactly as sent, one channel per Zenoh key (topic = the key).  MAVLink keys use message
  encoding ``mavlink2`` and the schema ``emberswarm`` (schema encoding ``mavlink-xml``, data = the dialect
  XML; the files it includes are attachments ``mavlink/common.xml`` ...).  Binary payloads use message
  encodings ``emberswarm-snapshot-v1`` / ``-transitions-v1`` / ``-policy-v1`` with a text spec as schema,
  JSON keys ``json``;
* decoded views in Foxglove protobuf schemas (``/world/fire`` ... see :mod:`.foxglove_views`);
* metadata records ``emberswarm`` (versions, dialect hash, start time, mission) and ``config``.

Log time = receive time (ns since the Unix epoch); publish time = the sender's tick-derived time
(the world's EMBER_TICK ``time_ms`` anchored to the receive time of the first tick) for anything that
carries a tick, otherwise the receive time.  Chunks are zstd compressed and closed at least every
``flush_interval`` seconds (0.5 s), so a recorder killed with SIGKILL loses at most that much.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import queue
import threading
import time
from collections import Counter, OrderedDict
from pathlib import Path
from typing import TYPE_CHECKING

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from protocol import dialect, keys
from protocol.constants import PROTOCOL_VERSION

from . import foxglove_views as fv
from .wire import (
    JSON_KINDS,
    MAVLINK_KINDS,
    PAYLOAD_KINDS,
    ConfigUpdate,
    DroneUpdate,
    EventUpdate,
    Rejected,
    SnapshotUpdate,
    StatusUpdate,
    TickUpdate,
    WireDecoder,
)

if TYPE_CHECKING:  # zenoh is imported only where a live session exists
    from protocol.runtime import Runtime

PROFILE = "emberswarm"
MAVLINK_ENCODING = "mavlink2"
MAVLINK_SCHEMA_ENCODING = "mavlink-xml"
MAVLINK_SCHEMA_NAME = "emberswarm"
MAVLINK_INCLUDES = ("common.xml", "standard.xml", "minimal.xml")
ATTACHMENT_PREFIX = "mavlink/"
PAYLOAD_SCHEMA_ENCODING = "emberswarm-payload-spec"
FIFO_CAPACITY = 1 << 20  # samples the live recorder may hold back (LiveRecorder)
FIFO_IDLE_S = 0.005  # the live recorder's poll period while nothing waits

# topics of the decoded views
TOPIC_IMAGES = {"fire": "/world/fire", "rho_fire": "/world/rho_fire", "rho_cov": "/world/rho_cov",
                "seen": "/world/seen"}
TOPIC_GRID = "/world/grid"
TOPIC_CAMERA = "/world/camera"  # CameraCalibration of the images' top-down camera (foxglove_views.map_camera)
TOPIC_TF = "/tf"  # FrameTransform world -> that camera
TOPIC_DRONES = "/drones"
# the same cloud again under the fire image: Rerun's default 2D view of /world/fire holds only the entities
# below it, and draws them through the camera onto the map
TOPIC_MAP_DRONES = "/world/fire/drones"
TOPIC_EVENTS = "/events"
TOPIC_REJECTED = "/rejected"
TOPIC_METRICS = "/metrics"

PAYLOAD_SPECS = {
    "snapshot": ("ESSN", "header <4sHHIHBB (magic ESSN, version 1, grid N, tick, drones D, rho format 1, reserved 0); "
                 "then state uint8 N*N (0 empty, 1 vegetation, 2 burning, 3 burned), rho_fire uint16 N*N, "
                 "rho_cov uint16 N*N (0.001 steps), seen ceil(N*N/8) bytes packed little bit order, "
                 "drone_id uint8 D, drone_xy uint16 D*2; grids C-order [y, x]; little endian."),
    "transitions": ("ESTR", "header <4sHHBBHII (magic ESTR, version 1, obs_dim 54, drone_id, action dtype code "
                    "1=uint8/8=int64, reserved, policy_version, B); then obs float32 (B,54), action B, "
                    "reward float32 (B,), next_obs float32 (B,54), done uint8 (B,); little endian."),
    "gossip": ("ESGB", "header <4sHHH (magic ESGB, version 1, frame count F, reports held back by the sender's "
               "bandwidth cap); then F MAVLink 2 EMBER_MAP_GOSSIP frames (emberswarm.xml), the sender's own report "
               "first; little endian."),
    "policy": ("ESPW", "header <4sHHQQ (magic ESPW, version 1, reserved, policy_version uint64, body length "
               "uint64); then a safetensors body of float32 tensors; little endian."),
}


def _pkg_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("emberswarm")  # the installed distribution's (pyproject.toml), with no import of the face
    except PackageNotFoundError:  # pragma: no cover
        return "unknown"


def _pymavlink_dialect_dir() -> Path:
    import pymavlink

    return Path(pymavlink.__file__).parent / "dialects" / "v20"


class TickClock:
    """Sender time of a tick: EMBER_TICK ``time_ms`` anchored at the receive time of the first tick frame."""

    def __init__(self, keep: int = 4096) -> None:
        self.origin_ns: int | None = None
        self.times: OrderedDict[int, int] = OrderedDict()
        self.keep = keep
        self.period_ns = 0
        self.last: tuple[int, int] | None = None

    def on_tick(self, tick: int, time_ms: int, recv_ns: int) -> int:
        if self.origin_ns is None:
            self.origin_ns = recv_ns - time_ms * 1_000_000
        ns = self.origin_ns + time_ms * 1_000_000
        if self.last is not None and tick > self.last[0]:
            self.period_ns = (ns - self.last[1]) // (tick - self.last[0])
        self.last = (tick, ns)
        self.times[tick] = ns
        while len(self.times) > self.keep:
            self.times.popitem(last=False)
        return ns

    def time_of(self, tick: int | None, recv_ns: int) -> int:
        if tick is None or self.last is None:
            return recv_ns
        ns = self.times.get(tick)
        if ns is not None:
            return ns
        last_tick, last_ns = self.last
        return max(last_ns + (tick - last_tick) * self.period_ns, 0)


class McapRecorder:
    """Single-threaded MCAP writer of one mission's samples; feed it with :meth:`handle`.

    ``views=False`` records the wire only (no decoded Foxglove channels).  ``view_max_px``: the widest
    image / Grid view (larger grids are block-reduced, see foxglove_views; 0 = full size)."""

    def __init__(self, path: str | Path, mission: str, *, views: bool = True, flush_interval: float = 0.5,
                 chunk_size: int = 1 << 20, extra_metadata: dict[str, str] | None = None,
                 view_max_px: int = fv.VIEW_MAX_PX) -> None:
        self.path = Path(path)
        self.mission = keys.check_mission(mission)
        self.views = views
        self.view_max_px = _check_view_max_px(view_max_px)
        self.flush_interval = float(flush_interval)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self.writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self.writer.start(profile=PROFILE, library=f"emberswarm {_pkg_version()}")
        self.wire = WireDecoder(decode_payloads=views)
        self.clock = TickClock()
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self.counts: Counter[str] = Counter()  # messages written per topic
        self.messages = 0
        self.bytes = 0
        self.dropped = 0  # kept for the metrics' recorder_dropped: the live front end drops nothing
        self._seq: Counter[int] = Counter()
        self._last_flush = time.monotonic()
        self._unflushed = 0
        self._drones: dict[int, DroneUpdate] = {}
        self._cloud_tick: int | None = None
        self._first_cloud: tuple[int, int] | None = None  # (log, publish) ns of the first drone cloud written
        self._last_recv = 0
        self._config_texts: set[str] = set()
        self.closed = False
        self.end_seen = False  # an EMBER_TICK with the EPISODE_END flag arrived
        self.start_ns = time.time_ns()
        xml = dialect.XML_PATH.read_bytes()
        self.dialect_sha256 = hashlib.sha256(xml).hexdigest()
        self._mavlink_schema = self.writer.register_schema(MAVLINK_SCHEMA_NAME, MAVLINK_SCHEMA_ENCODING, xml)
        v20 = _pymavlink_dialect_dir()
        for name in MAVLINK_INCLUDES:
            data = (v20 / name).read_bytes()
            self.writer.add_attachment(self.start_ns, self.start_ns, ATTACHMENT_PREFIX + name, "application/xml", data)
        meta = {
            "package_version": _pkg_version(), "protocol_version": str(PROTOCOL_VERSION),
            "dialect_sha256": self.dialect_sha256, "dialect_stamp": dialect.source_hash(),
            "pymavlink_version": dialect._pymavlink_version(), "mission": self.mission,
            "start_time_ns": str(self.start_ns),
            "start_time": _dt.datetime.fromtimestamp(self.start_ns / 1e9, _dt.UTC).isoformat(),
            "log_time": "receive time, ns since the Unix epoch",
            "publish_time": "sender tick time (EMBER_TICK time_ms anchored at the first tick's receive time), "
                            "else receive time",
        }
        meta.update(extra_metadata or {})
        self.writer.add_metadata("emberswarm", meta)

    # ------------------------------------------------------------------ channels
    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._schemas[name] = self.writer.register_schema(name, encoding, data)
        return sid

    def _proto_schema(self, cls) -> int:
        return self._schema(cls.DESCRIPTOR.full_name, "protobuf", fv.schema_of(cls))

    def _raw_channel(self, key: str, kind: str | None) -> int:
        cid = self._channels.get(key)
        if cid is not None:
            return cid
        meta = {"zenoh_key": key, "kind": kind or "unknown"}
        if kind in MAVLINK_KINDS:
            sid, enc = self._mavlink_schema, MAVLINK_ENCODING
            meta.update(dialect_sha256=self.dialect_sha256, wire_protocol="2.0",
                        includes=",".join(ATTACHMENT_PREFIX + n for n in MAVLINK_INCLUDES))
        elif kind in PAYLOAD_KINDS:
            what = PAYLOAD_KINDS[kind]
            magic, spec = PAYLOAD_SPECS[what]
            sid = self._schema(f"emberswarm.{what}.v1", PAYLOAD_SCHEMA_ENCODING, spec.encode())
            enc = f"emberswarm-{what}-v1"
            meta.update(magic=magic, format_version="1")
        elif kind in JSON_KINDS:
            sid, enc = 0, "json"
        else:
            sid, enc = 0, "application/octet-stream"
        cid = self._channels[key] = self.writer.register_channel(key, enc, sid, meta)
        return cid

    def _view_channel(self, topic: str, cls) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._proto_schema(cls) if cls is not None else self._schema(
                fv.METRICS_NAME, "protobuf", fv.metrics_schema())
            cid = self._channels[topic] = self.writer.register_channel(topic, "protobuf", sid, {"view": "decoded"})
        return cid

    def _write(self, cid: int, topic: str, data: bytes, log_ns: int, pub_ns: int) -> None:
        seq = self._seq[cid]
        self._seq[cid] = seq + 1
        self.writer.add_message(cid, log_ns, data, pub_ns, seq & 0xFFFFFFFF)
        self.counts[topic] += 1
        self.messages += 1
        self.bytes += len(data)
        self._unflushed += 1

    # ------------------------------------------------------------------ input
    def handle(self, key: str, payload: bytes, recv_ns: int) -> None:
        """Record one sample (called from one thread only)."""
        recv_ns = max(recv_ns, self._last_recv)  # keep log time monotonic
        self._last_recv = recv_ns
        payload = bytes(payload)
        info = self.wire.kind_of(key)
        kind = info[0] if info else None
        dec = self.wire.feed(key, payload) if (self.views or kind == keys.WORLD_TICK) else None
        pub_ns = recv_ns
        if dec is not None:
            for u in dec.updates:
                if isinstance(u, TickUpdate):
                    self.clock.on_tick(u.tick, u.time_ms, recv_ns)
                    self.end_seen = self.end_seen or u.end
            pub_ns = self.clock.time_of(dec.tick, recv_ns)
        self._write(self._raw_channel(key, kind), key, payload, recv_ns, pub_ns)
        if self.views and dec is not None:
            for u in dec.updates:
                self._view(u, recv_ns, pub_ns)
        self.maybe_flush()

    def _view(self, u, recv_ns: int, pub_ns: int) -> None:
        if isinstance(u, DroneUpdate):
            if self._cloud_tick is not None and u.tick > self._cloud_tick:
                self._emit_cloud(recv_ns)
            self._cloud_tick = u.tick if self._cloud_tick is None else max(self._cloud_tick, u.tick)
            self._drones[u.id] = u
        elif isinstance(u, SnapshotUpdate):
            s = u.snapshot
            images, grid = fv.snapshot_views(s, pub_ns, self.view_max_px)
            self._camera(s.grid, recv_ns, pub_ns)  # again with every snapshot, for viewers that seek
            for name, data in images.items():
                self._write(self._view_channel(TOPIC_IMAGES[name], RawImage), TOPIC_IMAGES[name], data, recv_ns,
                            pub_ns)
            self._write(self._view_channel(TOPIC_GRID, Grid), TOPIC_GRID, grid, recv_ns, pub_ns)
        elif isinstance(u, EventUpdate):
            self._write(self._view_channel(TOPIC_EVENTS, Log), TOPIC_EVENTS,
                        fv.log(pub_ns, u.severity, u.text, u.source), recv_ns, pub_ns)
        elif isinstance(u, Rejected):
            self._write(self._view_channel(TOPIC_REJECTED, Log), TOPIC_REJECTED,
                        fv.log(recv_ns, 4, f"rejected {u.reason}: {u.size} bytes on {u.key}", "recorder"),
                        recv_ns, recv_ns)
        elif isinstance(u, StatusUpdate):
            rec = {"recorder_messages": self.messages, "recorder_rejected": sum(self.wire.rejected.values()),
                   "recorder_dropped": self.dropped}
            self._write(self._view_channel(TOPIC_METRICS, None), TOPIC_METRICS, fv.metrics(pub_ns, u.status, rec),
                        recv_ns, pub_ns)
        elif isinstance(u, ConfigUpdate):
            self.add_config(u.text)
            grid = u.config.get("config", {}).get("world", {}).get("grid")
            if isinstance(grid, int) and grid > 0:
                self._camera(grid, recv_ns, pub_ns)  # before the first drone cloud: its frame resolves at once

    def _camera(self, grid: int, recv_ns: int, pub_ns: int) -> None:
        if self.counts[TOPIC_TF] == 0 and self._first_cloud is not None:
            # The config (asked for by a query) came after the first drone cloud: the frames are stamped at that
            # cloud's times, so a viewer reading by log time resolves the cloud's frame from its first message.
            recv_ns, pub_ns = min(recv_ns, self._first_cloud[0]), min(pub_ns, self._first_cloud[1])
        tf, cal = fv.map_camera(grid, fv.reduction(grid, self.view_max_px), pub_ns)
        self._write(self._view_channel(TOPIC_TF, FrameTransform), TOPIC_TF, tf, recv_ns, pub_ns)
        self._write(self._view_channel(TOPIC_CAMERA, CameraCalibration), TOPIC_CAMERA, cal, recv_ns, pub_ns)

    def _emit_cloud(self, recv_ns: int) -> None:
        if not self._drones:
            return
        ds = sorted(self._drones.values(), key=lambda d: d.id)
        pub = self.clock.time_of(self._cloud_tick, recv_ns)
        data = fv.drones_cloud([d.id for d in ds], [d.x for d in ds], [d.y for d in ds], [d.mode for d in ds],
                               [d.payload for d in ds], pub)
        if self._first_cloud is None:
            self._first_cloud = (recv_ns, pub)
        self._write(self._view_channel(TOPIC_DRONES, PointCloud), TOPIC_DRONES, data, recv_ns, pub)
        self._write(self._view_channel(TOPIC_MAP_DRONES, PointCloud), TOPIC_MAP_DRONES, data, recv_ns, pub)

    def add_config(self, text: str) -> None:
        """A metadata record ``config`` (``{"json": text}``) for each distinct resolved config seen."""
        if text not in self._config_texts:
            self._config_texts.add(text)
            self.writer.add_metadata("config", {"json": text})

    def maybe_flush(self, force: bool = False) -> None:
        now = time.monotonic()
        if self._unflushed and (force or now - self._last_flush >= self.flush_interval):
            self.writer.flush()
            self._unflushed = 0
            self._last_flush = now

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.views and self._cloud_tick is not None:
            self._emit_cloud(self._last_recv)
        self.writer.finish()
        self._file.close()

    def stats(self) -> dict:
        return {"messages": self.messages, "bytes": self.bytes, "channels": len(self._channels),
                "rejected": dict(self.wire.rejected), "dropped": self.dropped, "out": str(self.path)}


def _check_view_max_px(v: int) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or v < 0:
        raise ValueError(f"view_max_px must be an integer >= 0 (0 = full size), got {v!r}")
    return v


# ---------------------------------------------------------------------------------------------- live
class LiveRecorder:
    """Subscribe to ``ember/<mission>/**`` through a protocol.runtime.Runtime and record into an
    :class:`McapRecorder`.

    The mission's samples wait in a Zenoh FIFO channel until the one writer thread takes them.  Zenoh's
    receive threads fill it without taking Python's GIL; a Python callback per sample cost the recorder an
    eighth to a quarter more CPU in missions, twice as much in a flood (docs/RECORDING.md).  Log time =
    receive time: the timestamp a sample got on entering a session with timestamping on (the recorder's, see
    nodes/recorder.py, or the first router on its way), else the time the writer took it.  A writer that runs
    behind (``record --nice``) catches up later and drops nothing; should it fall ``FIFO_CAPACITY`` samples
    behind, Zenoh's receive threads wait for it.
    Also asks the ``world/config`` queryable for the resolved config until it answers (every 2 s), and
    records liveliness changes (``alive/**``) as ``/events`` logs; these few go through a Python queue."""

    def __init__(self, rt: Runtime, recorder: McapRecorder, *, stop_at_end: bool = False,
                 capacity: int = FIFO_CAPACITY) -> None:
        self.rt = rt
        self.rec = recorder
        self.mission = recorder.mission
        self.capacity = int(capacity)
        self.q: queue.Queue = queue.Queue()  # liveliness changes, the config reply, the end marker
        self.stop_at_end = stop_at_end
        self.ended = threading.Event()
        self._stop = threading.Event()
        self._fifo = None
        self._alive = None
        self._writer = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._config = threading.Thread(target=self._ask_config, name="mcap-config", daemon=True)
        self.error: BaseException | None = None

    def _on_alive(self, sample) -> None:
        what = "joined" if str(sample.kind).endswith("PUT") else "left"
        self.q.put(("__alive__", f"{sample.key_expr} {what}".encode(), time.time_ns()))

    def start(self) -> LiveRecorder:
        import zenoh

        rt = self.rt
        rt.declare_keys(keys.mission_concrete(self.mission))  # cheap routes, see protocol.session.declare_keys
        self._fifo = rt.subscriber(keys.mission_all(self.mission), zenoh.handlers.FifoChannel(self.capacity))
        self._writer.start()
        try:
            self._alive = rt.alive_subscriber(keys.alive_all(self.mission), self._on_alive)
        except Exception:  # pragma: no cover - liveliness unsupported by the session
            pass
        self._config.start()
        return self

    def _ask_config(self) -> None:
        key = keys.world_config(self.mission)
        while not self._stop.is_set():
            try:
                got = self.rt.query(key, timeout=1.0)
            except Exception:  # e.g. the session closed under the query (stop)
                got = None
            if got is not None:
                self.q.put((key, got, time.time_ns()))
                return
            self._stop.wait(2.0)

    def _run(self) -> None:
        try:
            while True:
                self._drain_fifo()
                if not self._take_side_items():
                    break
                self.rec.maybe_flush()
                time.sleep(FIFO_IDLE_S)  # polled: the writer waits on two sources, the FIFO and the side queue
            self._drain_fifo()  # stop(): what the channel still holds
        except BaseException as err:  # surfaced by stop()
            self.error = err
            self.ended.set()

    def _drain_fifo(self) -> None:
        rec, fifo = self.rec, self._fifo
        while (sample := fifo.try_recv()) is not None:
            ts = sample.timestamp
            ns = time.time_ns() if ts is None else ts.get_time_as_ntp64().as_nanos()
            rec.handle(str(sample.key_expr), sample.payload.to_bytes(), ns)
            if self.stop_at_end and rec.end_seen:
                self.ended.set()

    def _take_side_items(self) -> bool:
        """Write the queued side items; False once the end marker (None) is taken."""
        rec = self.rec
        while True:
            try:
                item = self.q.get_nowait()
            except queue.Empty:
                return True
            if item is None:
                return False
            key, payload, ns = item
            if key == "__alive__":
                rec._write(rec._view_channel(TOPIC_EVENTS, Log), TOPIC_EVENTS,
                           fv.log(ns, 6, payload.decode(), "liveliness"), ns, ns)
            else:
                rec.handle(key, payload, ns)

    def stop(self) -> dict:
        """Undeclare, drain the queue, finish the file; returns the recorder's stats."""
        self._stop.set()
        if self._alive is not None:
            self.rt.release(self._alive)
        self.q.put(None)
        # No timeout: the file is closed only after the writer wrote every queued sample (a recorder at low
        # priority may hold a backlog at the end of a mission); a stuck one is SIGKILLed by whoever runs it.
        self._writer.join()
        if self._fifo is not None:
            self.rt.release(self._fifo)
        self.rec.close()
        if self.error is not None:
            raise self.error
        return self.rec.stats()


# ---------------------------------------------------------------------------------------------- add views
def add_views(raw: str | Path, out: str | Path, *, view_max_px: int = fv.VIEW_MAX_PX) -> dict:
    """Write ``out``: the wire recording ``raw`` (``record --raw-only``, or one made with ``--views-after``)
    with the decoded views, as a live recording with views would hold them.

    Every wire message goes through :meth:`McapRecorder.handle` again, in the order it was written, with its
    log time as the receive time; the liveliness logs on ``/events`` are copied; the ``emberswarm`` metadata
    keeps the original start time, connection and pid."""
    from mcap.reader import make_reader

    raw, out = Path(raw), Path(out)
    if raw.resolve() == out.resolve():
        raise ValueError("add_views needs a different output file")
    c0 = time.process_time()
    with open(raw, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}.get(PROFILE, {})
        if "mission" not in meta:
            raise ValueError(f"{raw} has no {PROFILE!r} metadata with the mission: not an emberswarm recording")
        keep = {k: meta[k] for k in ("start_time_ns", "start_time", "connect", "pid") if k in meta}
        rec = McapRecorder(out, meta["mission"], view_max_px=view_max_px,
                           extra_metadata={**keep, "views_added_from": raw.name})
        for _schema, channel, message in reader.iter_messages(log_time_order=False):  # the order it was handled
            if channel.topic.startswith(keys.ROOT + "/"):
                rec.handle(channel.topic, message.data, message.log_time)
            elif channel.topic == TOPIC_EVENTS:
                rec._write(rec._view_channel(TOPIC_EVENTS, Log), TOPIC_EVENTS, message.data, message.log_time,
                           message.publish_time)
        rec.close()
    return {**rec.stats(), "cpu_s": round(time.process_time() - c0, 3)}


# ---------------------------------------------------------------------------------------------- recover
def recover(broken: str | Path, out: str | Path) -> dict:
    """Rewrite a truncated or unfinished MCAP file into a valid one holding every complete record.

    Reads sequentially with the streaming reader (CRCs checked), stops at the first incomplete or
    corrupt record, and writes schemas, channels, messages, attachments and metadata again."""
    broken, out = Path(broken), Path(out)
    if broken.resolve() == out.resolve():
        raise ValueError("--recover needs a different --out file")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    new_schema: dict[int, int] = {}
    new_channel: dict[int, int] = {}
    counts = {"messages": 0, "attachments": 0, "metadata": 0, "error": None}
    profile, library = PROFILE, "emberswarm recover"
    with open(broken, "rb") as f_in, open(out, "wb") as f_out:
        w = Writer(f_out, compression=CompressionType.ZSTD)
        started = False
        try:
            for rec in StreamReader(f_in, validate_crcs=True, record_size_limit=1 << 31).records:
                kind = type(rec).__name__
                if kind == "Header":
                    profile, library = rec.profile, rec.library
                    continue
                if not started:
                    w.start(profile=profile, library=library)
                    started = True
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None:
                        continue
                    if ch.id not in new_channel:
                        sid = 0
                        if ch.schema_id:
                            if ch.schema_id not in new_schema:
                                s = schemas[ch.schema_id]
                                new_schema[ch.schema_id] = w.register_schema(s.name, s.encoding, s.data)
                            sid = new_schema[ch.schema_id]
                        new_channel[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid, dict(ch.metadata))
                    w.add_message(new_channel[ch.id], rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    counts["messages"] += 1
                elif isinstance(rec, Attachment):
                    w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
                    counts["attachments"] += 1
                elif isinstance(rec, Metadata):
                    w.add_metadata(rec.name, dict(rec.metadata))
                    counts["metadata"] += 1
                elif kind in ("DataEnd", "Footer"):
                    break
        except Exception as err:  # the truncation (EndOfFile, struct.error, CRC error, ...)
            counts["error"] = f"{type(err).__name__}: {err}"[:200]
        if not started:
            w.start(profile=profile, library=library)
        w.finish()
    counts["out"] = str(out)
    return counts
