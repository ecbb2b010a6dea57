"""Wire messages of a mission -> typed updates, shared by the MCAP recorder and the Rerun sink.

:class:`WireDecoder` classifies one Zenoh sample (key, payload bytes) by its key (protocol.keys.parse) and
decodes it with the strict protocol decoders.  It never raises on bad input: a frame the protocol
rejects becomes a :class:`Rejected` update (and is counted), an unknown key an :class:`Unknown` one.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field

from protocol import constants as C
from protocol import keys
from protocol.codec import Decoder, check_frame, mavlink
from protocol.envelope import unwrap
from protocol.errors import ProtocolError
from protocol.payloads import Snapshot, decode_gossip_batch, decode_policy, decode_snapshot, decode_transitions

# how each key kind is carried: "mavlink2" frames, a binary payload, JSON, or opaque bytes
MAVLINK_KINDS = frozenset({keys.DRONE_UP, keys.DRONE_DOWN, keys.WORLD_TICK, keys.WORLD_EVENTS, keys.WORLD_JOIN,
                           keys.WORLD_COMMAND})
PAYLOAD_KINDS = {keys.WORLD_SNAPSHOT: "snapshot", keys.TRAINER_TRANSITIONS: "transitions",
                 keys.TRAINER_POLICY: "policy", keys.DRONE_PEER: "gossip"}
JSON_KINDS = frozenset({keys.WORLD_STATUS, keys.WORLD_CONFIG})


@dataclass
class DroneUpdate:
    id: int
    tick: int
    x: int
    y: int
    mode: int
    payload: int
    energy: int
    grid: int


@dataclass
class TickUpdate:
    tick: int
    episode: int
    time_ms: int
    drones: int
    flags: int

    @property
    def end(self) -> bool:
        return bool(self.flags & C.TICK_EPISODE_END)


@dataclass
class SnapshotUpdate:
    snapshot: Snapshot


@dataclass
class StatusUpdate:
    status: dict


@dataclass
class ConfigUpdate:
    config: dict
    text: str


@dataclass
class EventUpdate:
    tick: int | None
    severity: int  # MAVLink MAV_SEVERITY (0 emergency .. 7 debug)
    text: str
    source: str
    kind: str = "event"  # event, drop, detection


@dataclass
class Rejected:
    key: str
    reason: str
    size: int


@dataclass
class Unknown:
    key: str


@dataclass
class Decoded:
    """One classified sample: the key kind, the tick it carries (if any) and its updates."""

    kind: str | None
    tick: int | None = None
    updates: list = field(default_factory=list)


class WireDecoder:
    """Decode samples of one mission.  ``rejected`` counts rejections by reason, ``counts`` samples by kind."""

    def __init__(self, decode_payloads: bool = True) -> None:
        self.decoder = Decoder()
        self.decode_payloads = decode_payloads
        self._kinds: dict[str, tuple[str, int | None] | None] = {}
        self.rejected: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()
        self.last_tick: int | None = None

    def kind_of(self, key: str) -> tuple[str, int | None] | None:
        info = self._kinds.get(key, False)
        if info is False:
            try:
                k = keys.parse(key)
                info = (k.kind, k.id)
            except ProtocolError:
                info = None
            if len(self._kinds) < 10_000:
                self._kinds[key] = info
        return info

    def _reject(self, out: Decoded, key: str, reason: str, size: int) -> Decoded:
        self.rejected[reason] += 1
        out.updates.append(Rejected(key, reason, size))
        return out

    def feed(self, key: str, payload: bytes) -> Decoded:
        info = self.kind_of(key)
        if info is None:
            self.counts["unknown"] += 1
            return Decoded(None, None, [Unknown(key)])
        kind, _id = info
        self.counts[kind] += 1
        out = Decoded(kind)
        if kind in PAYLOAD_KINDS or kind in JSON_KINDS:
            # a signed mission's payloads come in their envelope (protocol.envelope): shown, not acted on, so
            # read without the key (the recording keeps the envelope as sent)
            try:
                payload = unwrap(payload)
            except ProtocolError as err:
                return self._reject(out, key, err.reason, len(payload))
        if kind == keys.DRONE_UP:
            reason = check_frame(payload)  # drone up-links: their content no view shows
            if reason is not None:
                return self._reject(out, key, reason, len(payload))
        elif kind in MAVLINK_KINDS:
            try:  # the strict checks without pymavlink's message object: ~2x cheaper per observation frame
                msgid, sysid, msg = self.decoder.decode_fields(payload)
            except ProtocolError as err:
                return self._reject(out, key, err.reason, len(payload))
            self._mavlink(msgid, sysid, msg, out)
        elif kind == keys.WORLD_SNAPSHOT:
            if not self.decode_payloads:
                return out
            try:
                snap = decode_snapshot(payload)
            except ProtocolError as err:
                return self._reject(out, key, err.reason, len(payload))
            out.tick = int(snap.tick)
            out.updates.append(SnapshotUpdate(snap))
        elif kind == keys.DRONE_PEER:
            if self.decode_payloads:
                try:
                    decode_gossip_batch(payload)
                except ProtocolError as err:
                    return self._reject(out, key, err.reason, len(payload))
        elif kind == keys.TRAINER_TRANSITIONS or kind == keys.TRAINER_POLICY:
            if self.decode_payloads:
                try:
                    if kind == keys.TRAINER_POLICY:
                        version, tensors = decode_policy(payload)
                        out.updates.append(EventUpdate(None, 6, f"policy v{version}: {len(tensors)} tensors",
                                                       "trainer", "policy"))
                    else:
                        decode_transitions(payload)
                except ProtocolError as err:
                    return self._reject(out, key, err.reason, len(payload))
        elif kind in JSON_KINDS:
            try:
                data = json.loads(bytes(payload))
                if not isinstance(data, dict):
                    raise ValueError("not an object")
            except (ValueError, UnicodeDecodeError):
                return self._reject(out, key, "bad_json", len(payload))
            if kind == keys.WORLD_STATUS:
                t = data.get("tick")
                out.tick = int(t) if isinstance(t, int) else None
                out.updates.append(StatusUpdate(data))
            else:
                out.updates.append(ConfigUpdate(data, bytes(payload).decode()))
        if out.tick is not None and (self.last_tick is None or out.tick > self.last_tick):
            self.last_tick = out.tick
        return out

    def _mavlink(self, msgid: int, sysid: int, msg, out: Decoded) -> None:
        tick = getattr(msg, "tick", None)
        out.tick = int(tick) if tick is not None else None
        if msgid == C.MSG_OBSERVATION:
            out.updates.append(DroneUpdate(sysid, int(msg.tick), int(msg.x), int(msg.y), int(msg.mode),
                                           int(msg.payload), int(msg.energy), int(msg.grid)))
        elif msgid == C.MSG_TICK:
            out.updates.append(TickUpdate(int(msg.tick), int(msg.episode), int(msg.time_ms), int(msg.drones),
                                          int(msg.flags)))
        elif msgid == C.MSG_PAYLOAD_DROP:
            out.updates.append(EventUpdate(
                out.tick, 6, f"drone {sysid} dropped at ({msg.x},{msg.y}) r={msg.radius}: "
                f"{msg.extinguished} cells out, {msg.payload_left} left", f"drone/{sysid}", "drop"))
        elif msgid == C.MSG_FIRE_DETECTION:
            n = bin(int(msg.burning)).count("1")
            out.updates.append(EventUpdate(out.tick, 5, f"drone {sysid} sees {n} burning cells at ({msg.x},{msg.y})",
                                           f"drone/{sysid}", "detection"))
        elif msgid == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
            # decode_fields gives char fields as pymavlink does: str, cut at the first NUL
            out.updates.append(EventUpdate(self.last_tick, int(msg.severity), msg.text, f"system/{sysid}", "event"))
        elif msgid == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:  # a ground station's, forwarded by `emberswarm mavlink`
            out.updates.append(EventUpdate(self.last_tick, 5, f"command {msg.command} for system {msg.target_system} "
                                           f"from system {sysid}", f"system/{sysid}", "command"))
        elif msgid == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            out.updates.append(EventUpdate(self.last_tick, 6, f"system {sysid}: command {msg.command} result "
                                           f"{msg.result}", f"system/{sysid}", "command"))

