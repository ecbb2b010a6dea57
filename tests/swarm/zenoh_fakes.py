"""Zenoh's samples and queries as the nodes' callbacks receive them, for the in-process tests (no session):
test_swarm_world_unit and test_payload_auth_nodes feed the callbacks these."""

from __future__ import annotations

import zenoh


class Bytes:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class Sample:
    def __init__(self, key: str, data: bytes = b"", kind=zenoh.SampleKind.PUT) -> None:
        self.key_expr, self.payload, self.kind = key, Bytes(data), kind


class Query:
    """A query on ``key`` with ``data`` as its payload (None: none); its replies are kept in order."""

    def __init__(self, key: str, data: bytes | None) -> None:
        self.key_expr, self.payload = key, None if data is None else Bytes(data)
        self.replies: list[bytes] = []

    def reply(self, key, data: bytes) -> None:
        self.replies.append(data)
