"""A drone process's membership of a mission: asking the world for drone ids, and for the mission's config.

Both go over queries (protocol.runtime): ``world/join`` answers each request with a JOIN_REPLY (MAVLink,
signed when the mission signs) and ``world/config`` with the mission's config (sealed in the payload
envelope).  Every reply of a try is read, so that a second replier cannot hide the world's answer.
"""

from __future__ import annotations

import os
import random
import threading
import time
from collections.abc import Callable

from protocol import constants as C
from protocol import keys, messages
from protocol.codec import Decoder, Encoder
from protocol.envelope import PayloadAuth
from protocol.runtime import Runtime
from protocol.signing import SigningKey
from protocol.world_config import ConfigReader, KeyMismatch

# A config reply sealed under another key (or none) this many tries in a row: this process holds the wrong key.
KEY_MISMATCH_TRIES = 3
JOIN_RETRY_S = 0.2  # no world answered this try
JOIN_REFUSED_RETRY_S = 1.0  # the world is full, or the asked id is taken: a drone may leave


class Membership:
    """Joins one drone at a time and fetches the config, until ``stop`` is set or ``join_wait`` s pass."""

    def __init__(self, mission: str, signing_key: SigningKey | None, auth: PayloadAuth, stop: threading.Event, *,
                 strict_ids: bool, join_wait: float, log: Callable[[str], None]) -> None:
        self.mission, self.signing_key, self.auth, self.stop = mission, signing_key, auth, stop
        self.strict_ids, self.join_wait, self.log = strict_ids, join_wait, log

    def join(self, rt: Runtime, requested: int) -> int:
        """A drone id from the world: ``requested`` (0 = any), or any free one when it is taken and the ids
        were not asked for by the user."""
        # Every joining process signs as the same "unassigned" system: its own link id keeps the replay
        # check of one requester from refusing another one's older clock.
        enc = Encoder(C.SYSID_UNASSIGNED, C.COMP_AGENT, signing_key=self.signing_key, link_id=os.getpid() % 256)
        dec = Decoder(signing_key=self.signing_key)
        deadline = time.monotonic() + self.join_wait
        req = requested
        while not self.stop.is_set():
            if time.monotonic() > deadline:
                raise TimeoutError(f"no world answered on {keys.world_join(self.mission)} "
                                   f"within {self.join_wait:.0f} s")
            nonce = random.getrandbits(64)
            got = rt.replies(keys.world_join(self.mission),
                             messages.join_request_frame(enc, nonce, C.ROLE_DRONE, req, f"agent-{req or 'any'}"))
            msg = next((m for m in (dec.try_decode(raw, expected_sysid=C.SYSID_WORLD, allowed={C.MSG_JOIN_REPLY})
                                    for raw in got) if m is not None and m.nonce == nonce), None)
            if msg is None:
                time.sleep(JOIN_RETRY_S)
                continue
            if msg.status == C.JOIN_OK and msg.drone_id:
                return int(msg.drone_id)
            status = C.JOIN_STATUS_NAMES.get(msg.status, str(msg.status))
            if msg.status == C.JOIN_ID_TAKEN and not self.strict_ids:
                req = 0  # our old id is gone: take any free one
                continue
            if msg.status in (C.JOIN_FULL, C.JOIN_ID_TAKEN):
                self.log(f"join refused ({status}); retrying")
                time.sleep(JOIN_REFUSED_RETRY_S)
                continue
            raise RuntimeError(f"join refused: {status}")
        raise KeyboardInterrupt

    def config(self, rt: Runtime, wait_s: float = 30.0) -> dict:
        """The world's config (authenticated when the mission signs); KeyMismatch when the only replies, try
        after try, are sealed under another key than ours (or we have none, or they are not sealed)."""
        reader = ConfigReader(self.auth, self.mission)
        deadline, refused = time.monotonic() + wait_s, 0
        while not self.stop.is_set() and time.monotonic() < deadline:
            conf = rt.ask(reader.key, wait_s=min(1.0, max(deadline - time.monotonic(), 0.0)), payload=reader.request,
                          accept_with=reader.accept, stop=self.stop)
            if conf is not None:
                return conf
            refused = refused + 1 if reader.mismatch else 0
            if refused >= KEY_MISMATCH_TRIES:
                raise KeyMismatch(f"refused by mission {self.mission!r}: {reader.mismatch}")
        raise TimeoutError("the world did not serve its config")
