"""The world's config over its ``world/config`` queryable, authenticated when the mission signs.

A requester sends a fresh nonce as the query's payload; the world seals its JSON reply with that nonce as
the envelope's context (protocol.envelope), so neither a second replier without the mission key nor a
recorded reply of an earlier query is taken.  A requester whose key differs from the world's learns it
from the reply's key fingerprint, and says so (:class:`ConfigReader`)::

    reader = ConfigReader(auth, mission)
    conf = rt.ask(keys.world_config(mission), wait_s=30, payload=reader.request, accept_with=reader.accept)
    if conf is None and reader.mismatch:
        raise KeyMismatch(reader.mismatch)
"""

from __future__ import annotations

import json
import os

from protocol import constants as C
from protocol import envelope, keys
from protocol.envelope import PayloadAuth, Sealer
from protocol.errors import ProtocolError

NONCE_BYTES = 8
WORLD = frozenset({C.SYSID_WORLD})


class KeyMismatch(RuntimeError):
    """This process's mission key is not the world's (or one of them has none): it cannot fly this mission."""


def seal_reply(sealer: Sealer, key_expr: str, request: bytes | None, config_json: bytes) -> bytes:
    """The world's reply to one config query: its JSON sealed for this query's nonce."""
    return sealer.seal(key_expr, config_json, context=request or b"")


class ConfigReader:
    """Checks config replies for one requester; :attr:`mismatch` says why the last try was refused when the
    world holds another key (or none), naming both fingerprints."""

    def __init__(self, auth: PayloadAuth, mission: str) -> None:
        self.auth, self.key = auth, keys.world_config(mission)
        self.mismatch: str | None = None

    def request(self) -> bytes:
        return os.urandom(NONCE_BYTES)

    def accept(self, request: bytes, raw: bytes) -> dict | None:
        """The config dict of a good reply to ``request``, else None (counted by reason in ``auth``)."""
        if not self.auth.enabled and envelope.is_sealed(raw):
            try:
                fp = envelope.parse_header(raw).fingerprint.hex()
            except ProtocolError:
                return None
            self.auth.count("wrong_key")
            self.mismatch = (f"the mission is signed (the world's key has fingerprint {fp}) and this process has "
                             "no key: set EMBERSWARM_SIGNING_KEY or EMBERSWARM_SIGNING_KEY_FILE")
            return None
        try:
            _, payload = self.auth.open(self.key, raw, senders=WORLD, context=request)
        except ProtocolError as err:
            if err.reason == "wrong_key":
                self.mismatch = (f"this process's mission key (fingerprint {self.auth.fingerprint}) is not the "
                                 f"world's: {err.detail}")
            elif err.reason == "unsigned":
                self.mismatch = (f"the world's config is not sealed: the mission is unsigned, and this process holds "
                                 f"a key (fingerprint {self.auth.fingerprint}); unset EMBERSWARM_SIGNING_KEY")
            return None
        try:
            conf = json.loads(payload)
        except (ValueError, UnicodeDecodeError):
            conf = None
        if not isinstance(conf, dict) or "config" not in conf:
            self.auth.count("bad_json")
            return None
        self.mismatch = None
        return conf
