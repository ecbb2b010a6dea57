"""MAVLink 2 message signing with a per-mission secret (off by default).

The secret is 32 bytes.  It comes from the environment variable ``EMBERSWARM_SIGNING_KEY`` (64 hex
digits, or base64 / url-safe base64 of 32 bytes) or from a key file named by
``EMBERSWARM_SIGNING_KEY_FILE`` (the same text, or exactly 32 raw bytes).  :class:`SigningKey` never
shows the secret in ``repr``/``str`` and error messages never quote it.

A signed frame carries a 13-byte block: ``link_id`` (1 byte), ``timestamp`` (6 bytes, little endian, units
of 10 microseconds since 2015-01-01 00:00 UTC) and ``signature`` = the first 6 bytes of
``sha256(secret + frame-without-the-last-6-bytes)`` (header, payload, CRC, link id and timestamp), as the
MAVLink 2 specification and pymavlink compute it.  Senders use pymavlink's own signing (``Encoder``);
receivers check with :class:`SignatureChecker`: the signature must match, and the timestamp must be newer
than the last accepted one of the same ``(sysid, compid, link_id)`` stream (else ``replay``).  The first
frame of a new stream is accepted unless it is more than ``new_stream_max_age_s`` older than our clock.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import os
import secrets
import threading
import time
from collections.abc import Mapping
from pathlib import Path

from protocol.errors import ProtocolError

ENV_KEY = "EMBERSWARM_SIGNING_KEY"
ENV_KEY_FILE = "EMBERSWARM_SIGNING_KEY_FILE"
KEY_BYTES = 32
SIGNATURE_BLOCK = 13  # link_id 1 + timestamp 6 + signature 6
MAVLINK_EPOCH = 1420070400  # 2015-01-01T00:00:00Z in Unix seconds
TIMESTAMP_UNITS_PER_S = 100_000  # 10 microseconds


def timestamp_now() -> int:
    """The current MAVLink signing timestamp (10 us units since 2015-01-01 UTC)."""
    return int((time.time() - MAVLINK_EPOCH) * TIMESTAMP_UNITS_PER_S)


class SigningKey:
    """A 32-byte mission secret that does not print itself."""

    __slots__ = ("_secret",)

    def __init__(self, secret: bytes) -> None:
        if not isinstance(secret, (bytes, bytearray)) or len(secret) != KEY_BYTES:
            raise ProtocolError("bad_key", f"a signing key must be exactly {KEY_BYTES} bytes")
        self._secret = bytes(secret)

    @property
    def secret(self) -> bytes:
        return self._secret

    def __repr__(self) -> str:
        return "SigningKey(<redacted>)"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SigningKey) and hmac.compare_digest(self._secret, other._secret)

    def __hash__(self) -> int:
        return hash(("SigningKey", hashlib.sha256(self._secret).digest()))

    def __reduce__(self):  # refuse to be pickled into logs or queues by accident
        raise TypeError("SigningKey cannot be pickled; pass it through the environment or a key file")

    @staticmethod
    def generate() -> SigningKey:
        return SigningKey(secrets.token_bytes(KEY_BYTES))

    def to_hex(self) -> str:
        """The text form for ``EMBERSWARM_SIGNING_KEY`` or a key file (handle with care)."""
        return self._secret.hex()

    @staticmethod
    def from_text(text: str) -> SigningKey:
        """Parse 64 hex digits or base64 / url-safe base64 of 32 bytes (surrounding whitespace ignored)."""
        s = text.strip()
        if len(s) == 2 * KEY_BYTES:
            try:
                return SigningKey(bytes.fromhex(s))
            except ValueError:
                pass
        padded = s + "=" * (-len(s) % 4)
        for altchars in (None, b"-_"):
            try:
                raw = base64.b64decode(padded, altchars=altchars, validate=True)
            except (binascii.Error, ValueError):
                continue
            if len(raw) == KEY_BYTES:
                return SigningKey(raw)
        raise ProtocolError("bad_key", "expected 64 hex digits or base64 of 32 bytes")

    @staticmethod
    def from_file(path: str | Path) -> SigningKey:
        """A key file holds the text form, or exactly 32 raw bytes."""
        try:
            data = Path(path).read_bytes()
        except OSError as err:
            raise ProtocolError("bad_key", f"cannot read key file {str(path)!r}: {err.strerror}") from None
        if len(data) == KEY_BYTES:
            try:
                return SigningKey.from_text(data.decode("ascii"))
            except (UnicodeDecodeError, ProtocolError):
                return SigningKey(data)
        try:
            return SigningKey.from_text(data.decode("ascii"))
        except UnicodeDecodeError:
            raise ProtocolError("bad_key", f"key file {str(path)!r} is not text or 32 raw bytes") from None

    @staticmethod
    def from_env(environ: Mapping[str, str] | None = None) -> SigningKey | None:
        """The key from ``EMBERSWARM_SIGNING_KEY`` or ``EMBERSWARM_SIGNING_KEY_FILE``; None = no signing."""
        env = os.environ if environ is None else environ
        text = env.get(ENV_KEY)
        if text:
            return SigningKey.from_text(text)
        path = env.get(ENV_KEY_FILE)
        if path:
            return SigningKey.from_file(path)
        return None


def as_key(key: SigningKey | bytes | None) -> SigningKey | None:
    if key is None or isinstance(key, SigningKey):
        return key
    return SigningKey(key)


def compute_signature(secret: bytes, signed_part: bytes | bytearray | memoryview) -> bytes:
    """First 6 bytes of sha256(secret + header + payload + crc + link_id + timestamp)."""
    h = hashlib.sha256(secret)
    h.update(signed_part)
    return h.digest()[:6]


class SignatureChecker:
    """Verifies signatures and rejects replays, per ``(sysid, compid, link_id)`` stream.  Thread safe."""

    def __init__(self, key: SigningKey | bytes, new_stream_max_age_s: float | None = 60.0) -> None:
        k = as_key(key)
        assert k is not None
        self._key = k
        self.new_stream_max_age = (None if new_stream_max_age_s is None
                                   else int(new_stream_max_age_s * TIMESTAMP_UNITS_PER_S))
        self.last_timestamp: dict[tuple[int, int, int], int] = {}
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"SignatureChecker(streams={len(self.last_timestamp)})"

    def check(self, frame: bytes | bytearray) -> tuple[int, int]:
        """Check one complete signed MAVLink 2 frame: ``(link_id, timestamp)``, or ProtocolError."""
        if len(frame) < 12 + SIGNATURE_BLOCK or not frame[2] & 0x01:
            raise ProtocolError("unsigned", "signing is required on this link")
        sig = bytes(frame[-6:])
        expect = compute_signature(self._key.secret, memoryview(frame)[:-6])
        if not hmac.compare_digest(sig, expect):
            raise ProtocolError("bad_signature")
        link_id = frame[-13]
        timestamp = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[5], frame[6], link_id)
        with self._lock:
            last = self.last_timestamp.get(stream)
            if last is None:
                if (self.new_stream_max_age is not None
                        and timestamp + self.new_stream_max_age < timestamp_now()):
                    raise ProtocolError("replay", "timestamp of a new stream is too old")
            elif timestamp <= last:
                raise ProtocolError("replay", f"timestamp {timestamp} not newer than {last}")
            self.last_timestamp[stream] = timestamp
        return link_id, timestamp
