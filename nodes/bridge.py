"""`emberswarm mavlink`: one mission's Zenoh key space as MAVLink vehicles for ground stations.

Zenoh side: the drones' observation frames (``drone/*/down``), the world's ticks, status, config and events,
and the drones' liveliness; commands go to ``world/command`` and their COMMAND_ACKs come back on
``world/events``.  MAVLink side: a connection string (``udpout:127.0.0.1:14550``, what a GCS listens on;
``udpin:…``; ``tcpin:…``, any number of ground stations: protocol.gcs_links).  What is sent is
:class:`protocol.gcs.GroundView`'s, each frame numbered as it goes out; this file only moves bytes and keeps
the clock.  docs/MAVLINK.md says what a ground station sees.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from collections.abc import Sequence

import zenoh

from protocol import constants as C
from protocol import keys
from protocol.codec import Decoder
from protocol.envelope import PayloadAuth
from protocol.errors import ProtocolError
from protocol.framing import FrameReader
from protocol.gcs import GeoOrigin, GroundView
from protocol.gcs_links import DEFAULT_OUT, DEFAULT_RATE_HZ, open_link
from protocol.gcs_services import params_from_config
from protocol.payloads import decode_snapshot
from protocol.runtime import Runtime
from protocol.signing import SigningKey
from protocol.world_config import WORLD, ConfigReader

from .signals import stop_on_signals

CONFIG_RETRY_S = 1.0
# Observation frames wait in Zenoh's own ring buffer (no Python callback per frame) until the next interval
# takes the newest per drone.  It keeps the newest OBS_RING frames of all drones together: three ticks of the
# largest swarm, so every live drone's newest frame is still there however fast the mission ticks.
OBS_RING = 3 * C.DRONE_ID_MAX
# A ground station needs each drone's newest observation once per interval, so the bridge subscribes to
# them only for a window before each interval: OBS_WINDOW_TICKS of the world's ticks (at least
# OBS_WINDOW_MIN_S); a mission ticking too slowly for that to save anything keeps the subscription open.
# At 30 ticks/s and 2 Hz Zenoh then delivers a fifth of the frames into this process.
OBS_WINDOW_TICKS = 3
OBS_WINDOW_MIN_S = 0.05
# The loop's longest sleep: a command or its COMMAND_ACK waits at most this long in the bridge, each way
# (20 ms made the round trip's p99 reach 2 ticks at 20 ticks/s; an idle turn costs some 10 us).
POLL_S = 0.005
# An interval's frames go out together: a byte stream (TCP, serial) in one write, UDP in datagrams of whole
# frames up to this size (one Ethernet MTU less the IP and UDP headers, so none is fragmented).  Ground
# stations parse a datagram as bytes, frame after frame (pymavlink, MAVSDK, QGroundControl); at 250 drones
# one datagram per frame was 1,250 sendto calls an interval.
DATAGRAM_BYTES = 1500 - 28
MAX_RATE_HZ = 50.0  # the fastest a ground station may ask a message to come (the loop polls every POLL_S)
END_SNAPSHOT_WAIT_S = 1.0  # after the last tick, how long to wait for the world's last snapshot (final cells)


def geo_from_config(cfg: dict) -> GeoOrigin:
    """The geo origin of a resolved config (``config`` of the world's ``world/config`` reply; Config.to_dict())."""
    g, d = cfg["geo"], cfg["drones"]
    return GeoOrigin(float(g["base_lat"]), float(g["base_lon"]), float(g["base_alt_m"]), float(g["cruise_alt_m"]),
                     float(cfg["terrain"]["cell_size_m"]), int(d["base_x"]), int(d["base_y"]), float(g["tick_s"]),
                     float(g["battery_full_v"]), float(g["battery_empty_v"]))


class BridgeNode:
    """Zenoh → GroundView → MAVLink, at ``rate`` Hz, until SIGINT/SIGTERM (or ``stop_flag``), ``duration``
    seconds or (``until_end``) the mission's end; ``run()`` returns the stats.  ``out``: the MAVLink side, a
    connection string of protocol.gcs_links.open_link; ``status_text``: also send the world's tick text each
    interval.  The mission's signing key is the environment's (protocol.signing.SigningKey.from_env)."""

    def __init__(self, mission: str, out: str = DEFAULT_OUT, *, connect: Sequence[str] = (),
                 listen: Sequence[str] = (), mode: str = "peer", rate: float = DEFAULT_RATE_HZ,
                 lease_ms: int | None = None, status_text: bool = False) -> None:
        if not rate > 0:
            raise ValueError(f"rate must be > 0 Hz, got {rate!r}")
        self.mission, self.out, self.rate = keys.check_mission(mission), out, float(rate)
        self.connect, self.listen, self.mode, self.lease_ms = list(connect), list(listen), mode, lease_ms
        self.signing_key = signing_key = SigningKey.from_env()
        self.status_text = status_text
        self.stop_flag = threading.Event()
        self.rt: Runtime | None = None  # while run() runs
        self.link = None  # protocol.gcs_links' link, while run() runs
        self.decoder = Decoder()  # the world's frames (their signatures were checked by the drones)
        self.gcs_decoder = Decoder(signing_key=signing_key)  # what ground stations send
        self.auth = PayloadAuth(signing_key)  # the world's status, snapshots and config (protocol.envelope)
        self.config_reader = ConfigReader(self.auth, self.mission)
        self.status_key, self.snapshot_key = keys.world_status(self.mission), keys.world_snapshot(self.mission)
        self.readers: dict[int, FrameReader] = {}  # each client's bytes cut into frames apart
        self.view: GroundView | None = None
        self.q: queue.Queue = queue.Queue()
        self.time_ms = 0  # the world's clock, from EMBER_TICK
        self.tick = -1
        self.ended = False
        self.end_tick: int | None = None
        self.snapshot_tick = -1
        self.sent = 0
        self.intervals = 0
        self.received = 0
        self.observations_read = 0  # observation frames taken from Zenoh (only in the windows before intervals)
        # A ground station sees one observation per drone and interval, so only the newest is decoded (at 50
        # drones and 130 ticks/s the others are 6500 frames/s); the ring holds them without calling Python.
        self._observations = self._ticks = self._status = self._snapshots = None  # Zenoh rings: newest counts
        self._t0, self._cpu0 = time.monotonic(), time.process_time()
        self._tick_seen: tuple[float, int] | None = None  # (arrival, tick) of the first tick frame seen
        self.tick_period_s = 0.0  # the world's ticks as they arrive here, mean period since the first

    # ------------------------------------------------------------------------------------------ zenoh
    def _declare(self) -> None:
        """Everything the bridge publishes and subscribes to for the whole run (released with its runtime)."""
        rt, m = self.rt, self.mission
        put = self.q.put
        self.command_pub = rt.publisher(keys.world_command(m))
        rt.declare_keys(keys.each(m, keys.DRONE_DOWN))  # cheap routes, see protocol.session.declare_keys
        # the world's status (JSON, every tick) and snapshots (every few ticks): only the newest of each is
        # read, once per interval, from a one-slot ring
        self._status = rt.subscriber(keys.world_status(m), zenoh.handlers.RingChannel(1))
        self._snapshots = rt.subscriber(keys.world_snapshot(m), zenoh.handlers.RingChannel(1))
        # the world's clock: the newest EMBER_TICK per loop turn (the last one carries EPISODE_END)
        self._ticks = rt.subscriber(keys.world_tick(m), zenoh.handlers.RingChannel(1))
        rt.subscriber(keys.world_events(m), lambda s: put((str(s.key_expr), s.payload.to_bytes())))
        rt.alive_subscriber(keys.alive_drones(m), lambda s: put(("__alive__", f"{s.key_expr} {s.kind}".encode())),
                            history=False)

    def _config(self) -> dict | None:
        """One try at the world's resolved config (its ``world/config`` queryable), or None."""
        reader = self.config_reader
        request = reader.request()
        for raw in self.rt.replies(reader.key, request, CONFIG_RETRY_S):
            conf = reader.accept(request, raw)
            if conf is not None:
                return conf["config"]
        return None

    def _world_payload(self, key: str, sample) -> bytes | None:
        """A payload of the world's (opened: authenticated when the mission signs), or None (counted)."""
        return self.auth.try_open(key, sample.payload.to_bytes(), senders=WORLD)

    def _drain(self) -> None:
        while True:
            try:
                key, payload = self.q.get_nowait()
            except queue.Empty:
                return
            self._handle(key, payload)

    def _handle(self, key: str, payload: bytes) -> None:
        view = self.view
        if key == "__alive__":
            k, kind = payload.decode().rsplit(" ", 1)
            if not kind.endswith("PUT") and view is not None and not self.ended:  # not the mission's end
                view.on_lost(int(k.rsplit("/", 1)[1]))
            return
        msg = self.decoder.try_decode(payload)
        # world/events: its COMMAND_ACKs and STATUSTEXTs go on, framed anew by each drone's own encoder (one run
        # of sequence numbers); the project's own EMBER_FIRE_DETECTION and EMBER_PAYLOAD_DROP stay on Zenoh (no
        # ground station knows them; it reads them as STATUSTEXTs)
        frame = None if msg is None or view is None else view.relay(msg)
        if frame is not None:
            self.link.write(frame)
            self.sent += 1

    def _take_tick(self) -> None:
        """The world's newest EMBER_TICK since the last call: its tick, its clock, and whether it ended."""
        sample = self._ticks.try_recv()
        msg = None if sample is None else self.decoder.try_decode(sample.payload.to_bytes())
        if msg is None or msg.get_msgId() != C.MSG_TICK:
            return
        now, tick = time.monotonic(), int(msg.tick)
        if self._tick_seen is None or tick < self._tick_seen[1]:
            self._tick_seen = (now, tick)
        elif tick > self._tick_seen[1]:
            self.tick_period_s = (now - self._tick_seen[0]) / (tick - self._tick_seen[1])
        self.tick, self.time_ms = tick, int(msg.time_ms)
        if msg.flags & C.TICK_EPISODE_END and not self.ended:
            self.ended, self.end_tick = True, tick

    def _take_snapshot(self) -> None:
        """The world's newest snapshot since the last call: the drones' cells at its tick (after the newest
        observations, which it may be newer than) and how far the world's snapshots have got."""
        sample = self._snapshots.try_recv() if self.view is not None else None
        if sample is None:
            return
        payload = self._world_payload(self.snapshot_key, sample)
        try:
            snap = decode_snapshot(payload) if payload is not None else None
        except ProtocolError:
            snap = None
        if snap is None:
            return
        self._observe()
        self.view.on_positions(int(snap.tick), snap.drone_id, snap.drone_xy)
        self.snapshot_tick = max(self.snapshot_tick, int(snap.tick))

    def _period(self) -> float:
        """Seconds between two intervals: ``rate``'s, or shorter where a ground station asked a message to come
        more often (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM), down to MAX_RATE_HZ."""
        asked = self.view.fastest_interval_s() if self.view is not None else float("inf")
        return min(1.0 / self.rate, max(1.0 / MAX_RATE_HZ, asked))

    def _observation_window_s(self, period: float) -> float:
        """How long before an interval the bridge listens to the drones' observations (``period``: always)."""
        if not self.tick_period_s > 0:
            return period  # the world's pace is not known yet
        return min(period, max(OBS_WINDOW_MIN_S, OBS_WINDOW_TICKS * self.tick_period_s))

    def _listen_observations(self, on: bool) -> None:
        if on and self._observations is None:
            ring = zenoh.handlers.RingChannel(OBS_RING)
            self._observations = self.rt.subscriber(keys.drones_down(self.mission), ring)
        elif not on and self._observations is not None:
            self.rt.release(self._observations)
            self._observations = None

    def _observe(self) -> None:
        """Decode the newest frame of each drone since the last call (the ring's newest per key) into the view."""
        if self._observations is None:
            return
        newest = {}
        while (sample := self._observations.try_recv()) is not None:
            newest[str(sample.key_expr)] = sample.payload
            self.observations_read += 1
        for payload in newest.values():
            try:  # the fields only: no pymavlink message object (a quarter of the decoding)
                msgid, sysid, fields = self.decoder.decode_fields(payload.to_bytes())
            except ProtocolError:
                continue  # counted in decoder.rejected
            if msgid == C.MSG_OBSERVATION:
                self.view.on_observation(fields, self.time_ms, sysid)

    # ---------------------------------------------------------------------------------------- mavlink
    def _send(self, last: bool = False) -> None:
        """One interval; the ``last`` one (after the mission's end) sends every message not switched off, however
        recently it went (the drones' final cells)."""
        self._observe()
        self._take_snapshot()
        status = self._status.try_recv()
        payload = None if status is None else self._world_payload(self.status_key, status)
        if payload is not None:
            self.view.on_status(json.loads(payload))
        now = float("inf") if last else time.monotonic()
        frames = self.view.interval(self.time_ms, now)
        for chunk in write_chunks(frames, None if self.link.stream else DATAGRAM_BYTES):
            self.link.write(chunk)
        self.sent += len(frames)
        self.intervals += 1

    def _receive(self) -> None:
        """What ground stations sent, cut into frames (protocol.framing) and decoded; rejections counted by reason."""
        for _ in range(1000):  # bounded per loop turn: a flood cannot starve the telemetry
            got = self.link.poll()
            for gone in self.readers.keys() - self.link.clients.keys():  # a client that left: its partial frame too
                del self.readers[gone]
            if not got:
                return
            for client, data in got:
                self._frames_of(client, data)

    def _frames_of(self, client: int, data: bytes) -> None:
        self.received += 1
        reader = self.readers.get(client)
        if reader is None:
            reader = self.readers[client] = FrameReader(self.link.stream)
        for frame in reader.feed(data):
            if isinstance(frame, ProtocolError):
                self.gcs_decoder.rejected[frame.reason] += 1  # dropped while cutting the stream
                continue
            try:
                msg = self.gcs_decoder.decode(frame)
            except ProtocolError:
                continue  # counted in gcs_decoder.rejected
            frames, forward = self.view.handle(msg, time.monotonic_ns())
            if forward:
                self.command_pub.put(frame)  # as sent, signature and all: the world checks it again
            for reply in frames:  # to every client: each sees every frame of each drone's run
                self.link.write(reply)
                self.sent += 1

    def run(self, duration: float | None = None, until_end: bool = False) -> dict:
        """Open the MAVLink link and the Zenoh runtime, bridge until the stop; the stats (``out`` added)."""
        with stop_on_signals(self.stop_flag):
            try:
                self.link = open_link(self.out, C.SYSID_WORLD, C.COMP_SERVICE)
            except Exception as err:
                raise SystemExit(f"emberswarm mavlink: cannot open {self.out!r}: {err}") from None
            try:
                with Runtime(self.mode, self.connect, self.listen, self.lease_ms) as rt:
                    self.rt = rt
                    self._declare()
                    stats = self._bridge(duration, until_end)
            finally:
                self.rt = None
                self.link.close()
        stats["out"] = self.out
        return stats

    def _bridge(self, duration: float | None, until_end: bool) -> dict:
        stop = self.stop_flag
        t0 = self._t0 = time.monotonic()
        self._cpu0 = time.process_time()  # this process's CPU (its Zenoh threads too) from here on
        next_send = t0
        ended_at = None
        while not stop.is_set() and (duration is None or time.monotonic() - t0 < duration):
            if self.view is None:
                cfg = self._config()
                if cfg is None:
                    stop.wait(0.2)  # no world yet (a get without a queryable returns at once)
                    continue
                self.view = GroundView(geo_from_config(cfg), signing_key=self.signing_key,
                                       params=params_from_config(cfg), default_interval_s=1.0 / self.rate,
                                       status_text=self.status_text)
            self._take_tick()  # before the liveliness changes: drones that leave after the end are not lost
            self._drain()
            self._receive()
            now = time.monotonic()
            if until_end and self.ended:
                ended_at = ended_at or now
                # the last interval holds the cells the drones ended in: those of the world's last snapshot
                self._take_snapshot()
                if self.snapshot_tick >= self.end_tick or now - ended_at > END_SNAPSHOT_WAIT_S:
                    self._send(last=True)
                    break
            period = self._period()
            window = self._observation_window_s(period)
            if now >= next_send - window:
                self._listen_observations(True)
            if now >= next_send:
                self._send()
                next_send += period * max(1, int((now - next_send) / period) + 1)
                if window < period:
                    self._listen_observations(False)  # until the next window
            stop.wait(min(POLL_S, max(0.0, next_send - time.monotonic())))
        return self.stats()

    def stats(self) -> dict:
        v = self.view
        return {"sent": self.sent, "intervals": self.intervals, "received": self.received,
                "observations_read": self.observations_read, "tick_period_ms": round(1e3 * self.tick_period_s, 2),
                "vehicles": 0 if v is None else len(v.vehicles),
                "lost": [] if v is None else sorted(i for i, x in v.vehicles.items() if x.lost),
                "rejected": dict(self.gcs_decoder.rejected), "rejected_payloads": dict(self.auth.rejected),
                "ignored": {} if v is None else dict(v.counts),
                "commands": {} if v is None else dict(v.commands), "last_tick": self.tick,
                "cpu_s": round(time.process_time() - self._cpu0, 3), "wall_s": round(time.monotonic() - self._t0, 3),
                **self.link.stats()}


def write_chunks(frames: list[bytes], limit: int | None) -> list[bytes]:
    """``frames`` joined into writes: all in one (``limit`` None), else runs of whole frames of at most
    ``limit`` bytes (a frame longer than that goes alone)."""
    if limit is None:
        return [b"".join(frames)] if frames else []
    chunks, run, size = [], [], 0
    for f in frames:
        if run and size + len(f) > limit:
            chunks.append(b"".join(run))
            run, size = [], 0
        run.append(f)
        size += len(f)
    if run:
        chunks.append(b"".join(run))
    return chunks


def bridge(mission: str, out: str = DEFAULT_OUT, *, connect=(), listen=(), mode: str = "peer",
           rate: float = DEFAULT_RATE_HZ, duration: float | None = None, until_end: bool = False,
           lease_ms: int | None = None, status_text: bool = False) -> dict:
    """The ``emberswarm mavlink`` command: :class:`BridgeNode` until SIGINT/SIGTERM, ``duration`` or the
    mission's end."""
    node = BridgeNode(mission, out, connect=connect, listen=listen, mode=mode, rate=rate, lease_ms=lease_ms,
                      status_text=status_text)
    return node.run(duration=duration, until_end=until_end)
