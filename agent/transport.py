"""A drone process's transport: everything it sends and receives over Zenoh, as the drones see it.

Inbound, on Zenoh's threads: the world's and the trainer's liveliness, EMBER_TICK (the end of a
mission), new weights on ``trainer/policy``, other drones' gossip batches and each drone's observations
(queued for the loop).  Outbound: joining (one EMBER_JOIN_REQUEST per drone, with retries), fetching
the world's config and the transition batches for the trainer.  The loop that flies the drones is
agent.process.AgentProcess.
"""

from __future__ import annotations

import json
import os
import random
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from protocol import constants as C
from protocol import keys, messages, payloads
from protocol.codec import Decoder, Encoder
from protocol.errors import ProtocolError
from protocol.runtime import Runtime

from .gossip import Batch, Report


@dataclass
class Drone:
    id: int
    enc: Encoder
    decoder: Decoder
    pub: object = None
    sub: object = None
    peer_pub: object = None
    token: object = None
    last_tick: int = -1
    buf: list = field(default_factory=list)  # pending transitions


class WorldGone(Exception):
    pass


class AgentTransport:
    """The Zenoh side of a drone process: its callbacks, joining and the transitions it sends.  The state
    they share with the loop is set up by AgentProcess.__init__."""

    # ------------------------------------------------------------------ callbacks
    def _on_world_alive(self, sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.world_gone.clear()
            self.world_alive.set()
        else:
            self.world_alive.clear()
            self.world_gone.set()
            self.inbox.put(None)

    def _on_trainer_alive(self, sample) -> None:
        (self.trainer_alive.set if sample.kind == zenoh.SampleKind.PUT else self.trainer_alive.clear)()

    def _on_tick(self, sample) -> None:
        msg = self.tick_decoder.try_decode(sample.payload.to_bytes(), expected_sysid=C.SYSID_WORLD,
                                           allowed={C.MSG_TICK})
        if msg is None:
            return
        self.live_drones = int(msg.drones)
        if msg.flags & C.TICK_EPISODE_END:
            self.ended.set()
            self.inbox.put(None)
            with self.gossip_cv:
                self.gossip_cv.notify_all()

    def _on_policy(self, sample) -> None:
        with self.policy_lock:
            self.new_policy = sample.payload.to_bytes()

    def _on_peer(self, sample) -> None:
        """A gossip batch of another drone: checked (keys, MAVLink, signing) and kept for its tick."""
        try:
            sender = keys.parse(str(sample.key_expr)).id
            frames, over = payloads.decode_gossip_batch(sample.payload.to_bytes())
        except ProtocolError as err:
            self._count_rejected(err.reason)
            return
        if self.gossip is None or sender in self.gossip.row or not frames:
            return
        reports = []
        with self.gossip_cv:  # Zenoh may call back from several threads; the decoder keeps replay state
            for f in frames:
                msg = self.peer_decoder.try_decode(f, expected_sysid=sender, expected_compid=C.COMP_AGENT,
                                                   allowed={C.MSG_MAP_GOSSIP})
                if msg is None:
                    return  # counted by the decoder
                reports.append(Report(int(msg.origin), int(msg.tick), int(msg.hops), int(msg.x), int(msg.y),
                                      int(msg.burning)))
            if reports[0].origin != sender or reports[0].hops != 0:
                self._count_rejected("bad_gossip")
                return
            self.batches.setdefault(reports[0].tick, {})[sender] = Batch(sender, reports, over)
            self.gossip_cv.notify_all()

    def _count_rejected(self, reason: str) -> None:
        self.stats["rejected"][reason] = self.stats["rejected"].get(reason, 0) + 1

    def _down_cb(self, drone_id: int):
        def cb(sample) -> None:
            self.inbox.put((drone_id, sample.payload.to_bytes()))
        return cb

    # ------------------------------------------------------------------ joining
    def _join_one(self, rt: Runtime, requested: int) -> int:
        # Every joining process signs as the same "unassigned" system: its own link id keeps the replay
        # check of one requester from refusing another one's older clock.
        enc = Encoder(C.SYSID_UNASSIGNED, C.COMP_AGENT, signing_key=self.signing_key, link_id=os.getpid() % 256)
        dec = Decoder(signing_key=self.signing_key)
        deadline = time.monotonic() + self.join_wait
        req = requested
        while not self.stop_flag.is_set():
            if time.monotonic() > deadline:
                raise TimeoutError(f"no world answered on {keys.world_join(self.mission)} "
                                   f"within {self.join_wait:.0f} s")
            nonce = random.getrandbits(64)
            raw = rt.query(keys.world_join(self.mission),
                              messages.join_request_frame(enc, nonce, C.ROLE_DRONE, req, f"agent-{req or 'any'}"))
            if raw is None:
                time.sleep(0.2)
                continue
            msg = dec.try_decode(raw, expected_sysid=C.SYSID_WORLD, allowed={C.MSG_JOIN_REPLY})
            if msg is None or msg.nonce != nonce:
                time.sleep(0.2)
                continue
            if msg.status == C.JOIN_OK and msg.drone_id:
                return int(msg.drone_id)
            status = C.JOIN_STATUS_NAMES.get(msg.status, str(msg.status))
            if msg.status == C.JOIN_ID_TAKEN and not self.strict_ids:
                req = 0  # our old id is gone: take any free one
                continue
            if msg.status in (C.JOIN_FULL, C.JOIN_ID_TAKEN):
                self.log(f"join refused ({status}); retrying")
                time.sleep(1.0)
                continue
            raise RuntimeError(f"join refused: {status}")
        raise KeyboardInterrupt

    def _fetch_config(self, rt: Runtime, wait_s: float = 30.0) -> dict:
        conf = rt.ask(keys.world_config(self.mission), wait_s=wait_s, accept=json.loads, stop=self.stop_flag)
        if conf is None:
            raise TimeoutError("the world did not serve its config")
        return conf

    def _flush(self, d: Drone, version: int) -> None:
        if not d.buf:
            return
        obs = np.stack([b[0] for b in d.buf]).astype(np.float32)
        nxt = np.stack([b[3] for b in d.buf]).astype(np.float32)
        t = payloads.Transitions(d.id, version, obs, np.array([b[1] for b in d.buf], dtype=np.int64),
                                 np.array([b[2] for b in d.buf], dtype=np.float32), nxt,
                                 np.zeros(len(d.buf), dtype=bool))
        try:
            self.tr_pub.put(payloads.encode_transitions(t))
            self.stats["transitions_sent"] += len(d.buf)
        except ProtocolError as err:
            self.log(f"dropped transitions: {err}")
        d.buf = []
