"""The one exception type of the wire: everything malformed raises :class:`ProtocolError`."""

from __future__ import annotations


class ProtocolError(ValueError):
    """A frame, payload, key or setting violates the protocol.

    ``reason`` is a short stable tag that receivers count (e.g. ``"bad_crc"``, ``"truncated"``,
    ``"unknown_msgid"``, ``"sysid_mismatch"``, ``"out_of_range"``, ``"bad_signature"``, ``"replay"``,
    ``"too_long"``); the message adds detail for humans and never contains secret material.
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}" if detail else reason)
