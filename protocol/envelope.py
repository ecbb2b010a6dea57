"""The authenticated envelope of every non-MAVLink payload of a signed mission.

MAVLink frames carry their own signature (protocol.signing).  The payloads beside them (policy weights,
transition batches, snapshots, the world's status and config, gossip batches) are sealed here when the
mission signs, and opened by every process that acts on one::

    auth = PayloadAuth.from_env()                      # off (payloads as they are) without a mission key
    trainer = auth.sealer(C.SYSID_TRAINER)             # one sender: a system id and its own counter
    data = trainer.seal(key, payloads.encode_policy(v, arrays))
    sender, payload = auth.open(key, data, senders={C.SYSID_TRAINER})   # or ProtocolError(reason)

Layout (little endian), 52 bytes around the payload::

    magic "ESAE" | format version u16 | sender u8 (its MAVLink system id: drone 1..250, world 251,
    trainer 252, viewer 253) | reserved u8 | key fingerprint 8 bytes | counter u64 | timestamp u64
    (Unix ms) | payload length u32 | payload | tag 16 bytes

``tag`` = the first 16 bytes of HMAC-SHA256(payload key, len(key expression) u16 | key expression |
len(context) u16 | context | header | payload).  The payload key is derived from the mission secret
(:func:`derive_payload_key`), so the MAVLink signature and the envelope never share a key.  ``context``
binds a query's reply to the query: the requester's nonce, so a recorded reply cannot answer a later query.

Against replay a receiver keeps, per (sender, key expression), the last counter it accepted: a counter
must rise (a sender starts its counter at the clock's nanoseconds, so a restarted sender goes on above
its old one), and the timestamp must lie within ``window_s`` of the receiver's clock.  Rejections raise
``ProtocolError`` and are counted by reason in :attr:`PayloadAuth.rejected`: ``unsigned`` (a bare
payload on a signed mission), ``wrong_key`` (sealed under another mission key: both fingerprints in the
message), ``bad_tag``, ``replay``, ``stale``, ``wrong_sender``, ``truncated``, ``too_long``,
``bad_version``, ``malformed``.

The fingerprint (:func:`fingerprint`) names a key without revealing it: the first 8 bytes of a SHA-256
of the derived fingerprint key, shown in hex.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import struct
import threading
import time
from collections import Counter
from collections.abc import Collection
from typing import NamedTuple

from protocol.errors import ProtocolError
from protocol.signing import SigningKey

MAGIC = b"ESAE"
FORMAT_VERSION = 1
TAG_BYTES = 16
# magic, format version, sender, reserved, key fingerprint, counter, timestamp (Unix ms), payload length
_HEAD = struct.Struct("<4sHBB8sQQI")
HEADER_BYTES = _HEAD.size
OVERHEAD = HEADER_BYTES + TAG_BYTES
# the largest payload any key carries (payloads.MAX_POLICY_BYTES) and a margin for its own header
MAX_PAYLOAD_BYTES = 256 * 1024 * 1024 + 1024
# Clocks of the mission's hosts may differ by this much, and a sample may wait this long in a queue: as the
# first frame of a MAVLink signing stream (protocol.signing, new_stream_max_age_s).
WINDOW_S = 60.0
# Leaves payloads bare on a signed mission: only for `emberswarm bench distributed --envelope`, which pairs missions
# with and without envelopes (MAVLink signing stays on); never set it for a mission.
ENV_BENCH_OFF = "EMBERSWARM_BENCH_NO_ENVELOPE"
_LABEL_PAYLOAD = b"emberswarm payload envelope v1"
_LABEL_FINGERPRINT = b"emberswarm key fingerprint v1"


def derive_payload_key(key: SigningKey) -> bytes:
    """The envelope's HMAC key: HMAC-SHA256(mission secret, label), never the MAVLink signing key itself."""
    return hmac.new(key.secret, _LABEL_PAYLOAD, hashlib.sha256).digest()


def fingerprint(key: SigningKey) -> str:
    """A key's public name (16 hex digits): who holds which key can be told apart without showing it."""
    return _fingerprint_bytes(key).hex()


def _fingerprint_bytes(key: SigningKey) -> bytes:
    return hmac.new(key.secret, _LABEL_FINGERPRINT, hashlib.sha256).digest()[:8]


def _framed(text: bytes) -> bytes:
    return len(text).to_bytes(2, "little") + text


def _tag(payload_key: bytes, key_expr: str, context: bytes, head: bytes, payload) -> bytes:
    h = hmac.new(payload_key, _framed(key_expr.encode()), hashlib.sha256)
    h.update(_framed(bytes(context)))
    h.update(head)
    h.update(payload)
    return h.digest()[:TAG_BYTES]


class Header(NamedTuple):
    sender: int
    fingerprint: bytes
    counter: int
    timestamp_ms: int
    length: int


def parse_header(data: bytes | bytearray | memoryview) -> Header:
    """The checked header of an envelope (its structure only, no key needed): ProtocolError if malformed."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ProtocolError("bad_type", f"payload must be bytes, got {type(data).__name__}")
    if len(data) < 4 or bytes(data[:4]) != MAGIC:
        raise ProtocolError("unsigned", "not an authenticated envelope (the mission is signed)")
    if len(data) < OVERHEAD:
        raise ProtocolError("truncated", f"{len(data)} bytes < the envelope's {OVERHEAD}")
    magic, version, sender, reserved, fp, counter, stamp, length = _HEAD.unpack_from(data, 0)
    if version != FORMAT_VERSION:
        raise ProtocolError("bad_version", f"envelope format {version}, expected {FORMAT_VERSION}")
    if reserved != 0:
        raise ProtocolError("malformed", f"reserved byte {reserved}")
    if length > MAX_PAYLOAD_BYTES:
        raise ProtocolError("too_long", f"payload {length} bytes > {MAX_PAYLOAD_BYTES}")
    want = OVERHEAD + length
    if len(data) < want:
        raise ProtocolError("truncated", f"{len(data)} bytes, the envelope says {want}")
    if len(data) > want:
        raise ProtocolError("too_long", f"{len(data)} bytes, the envelope says {want}")
    return Header(sender, fp, counter, stamp, length)


def is_sealed(data: bytes | bytearray | memoryview) -> bool:
    return len(data) >= 4 and bytes(data[:4]) == MAGIC


def unwrap(data: bytes | bytearray | memoryview) -> bytes:
    """The payload inside an envelope without checking its tag (readers that only show, e.g. a replay of a
    recording without the key); bare payloads come back as they are."""
    if not is_sealed(data):
        return bytes(data)
    h = parse_header(data)
    return bytes(data[HEADER_BYTES:HEADER_BYTES + h.length])


class Sealer:
    """One sender's sealing: its system id, its key, its counter.  Thread safe."""

    def __init__(self, payload_key: bytes | None, fp: bytes, sender: int) -> None:
        if not 1 <= sender <= 255:
            raise ProtocolError("out_of_range", f"sender {sender!r} is not a system id 1..255")
        self._key, self._fp, self.sender = payload_key, fp, sender
        self._counter = time.time_ns()  # rises across restarts of the same sender
        self._lock = threading.Lock()

    @property
    def enabled(self) -> bool:
        return self._key is not None

    def seal(self, key_expr: str, payload: bytes, context: bytes = b"") -> bytes:
        """``payload`` in its envelope for ``key_expr`` (``payload`` itself when the mission is unsigned)."""
        if self._key is None:
            return payload
        if len(payload) > MAX_PAYLOAD_BYTES:
            raise ProtocolError("too_long", f"payload {len(payload)} bytes > {MAX_PAYLOAD_BYTES}")
        with self._lock:
            self._counter += 1
            counter = self._counter
        head = _HEAD.pack(MAGIC, FORMAT_VERSION, self.sender, 0, self._fp, counter, time.time_ns() // 1_000_000,
                          len(payload))
        return b"".join((head, payload, _tag(self._key, key_expr, context, head, payload)))


class PayloadAuth:
    """A process's payload authentication: sealers for its senders, and the checks of what it receives.

    Off (``key`` None: an unsigned mission) every payload passes as it is, as before envelopes existed."""

    def __init__(self, key: SigningKey | None, window_s: float = WINDOW_S) -> None:
        if os.environ.get(ENV_BENCH_OFF) == "1":
            key = None  # `bench distributed --envelope`'s arm without it; summary.json: payloads_signed false
        self.key = key
        self.window_ms = int(window_s * 1000)
        self._payload_key = None if key is None else derive_payload_key(key)
        self._fp = b"\0" * 8 if key is None else _fingerprint_bytes(key)
        self.fingerprint = None if key is None else self._fp.hex()
        self.rejected: Counter[str] = Counter()
        self._last: dict[tuple[int, str], int] = {}  # (sender, key expression) -> last accepted counter
        self._lock = threading.Lock()

    @staticmethod
    def from_env() -> PayloadAuth:
        """On with the mission key of ``EMBERSWARM_SIGNING_KEY`` / ``_FILE`` (protocol.signing), else off."""
        return PayloadAuth(SigningKey.from_env())

    @property
    def enabled(self) -> bool:
        return self._payload_key is not None

    def count(self, reason: str) -> None:
        """Count a payload refused by the caller's own check (e.g. a policy version's step)."""
        with self._lock:
            self.rejected[reason] += 1

    def sealer(self, sender: int) -> Sealer:
        return Sealer(self._payload_key, self._fp, sender)

    def open(self, key_expr: str, data: bytes | bytearray | memoryview, *, senders: Collection[int] | None = None,
             context: bytes = b"") -> tuple[int | None, bytes]:
        """``(sender, payload)`` of an envelope received on ``key_expr`` from one of ``senders`` (system ids;
        None = any), or ProtocolError (counted in :attr:`rejected`).  Unsigned missions: ``(None, data)``."""
        try:
            return self._open(key_expr, data, senders, context)
        except ProtocolError as err:
            self.count(err.reason)
            raise

    def try_open(self, key_expr: str, data, *, senders: Collection[int] | None = None,
                 context: bytes = b"") -> bytes | None:
        """The payload, or None for a rejected envelope (counted)."""
        try:
            return self.open(key_expr, data, senders=senders, context=context)[1]
        except ProtocolError:
            return None

    def _open(self, key_expr: str, data, senders, context: bytes) -> tuple[int | None, bytes]:
        if self._payload_key is None:
            return None, bytes(data)
        h = parse_header(data)
        view = memoryview(data)
        if h.fingerprint != self._fp:
            raise ProtocolError("wrong_key", f"sealed with the key of fingerprint {h.fingerprint.hex()}, this "
                                             f"process holds {self.fingerprint}")
        payload = view[HEADER_BYTES:HEADER_BYTES + h.length]
        tag = _tag(self._payload_key, key_expr, context, view[:HEADER_BYTES], payload)
        if not hmac.compare_digest(tag, bytes(view[HEADER_BYTES + h.length:])):
            raise ProtocolError("bad_tag", f"envelope from system {h.sender} on {key_expr[:80]!r}")
        if senders is not None and h.sender not in senders:
            raise ProtocolError("wrong_sender", f"system {h.sender} may not publish on {key_expr[:80]!r}")
        now = time.time_ns() // 1_000_000
        if abs(now - h.timestamp_ms) > self.window_ms:
            raise ProtocolError("stale", f"timestamp {h.timestamp_ms} ms is {(now - h.timestamp_ms) / 1000:.1f} s "
                                         f"from this clock (window {self.window_ms / 1000:.0f} s)")
        stream = (h.sender, key_expr)
        with self._lock:
            last = self._last.get(stream)
            if last is not None and h.counter <= last:
                raise ProtocolError("replay", f"counter {h.counter} not above {last}")
            self._last[stream] = h.counter
        return h.sender, bytes(payload)
