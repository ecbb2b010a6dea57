"""Gossip between drone processes (link.mode = gossip): each tick, this process's drones broadcast their reports
on ``drone/<id>/peer`` and read everyone's before they act, so that each drone's own maps (comms.peer, pure)
hold what reached it.

A batch from another drone is checked on the way in (its key, the payload envelope, each MAVLink frame's
system, signing and replay state, the sender's own report first) and kept for its tick; ``exchange`` waits
for the tick's batches until every live drone's is in, the mission ends, or its deadline passes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Protocol

import zenoh

from comms.peer import Batch, GossipPeer, Report
from core.config import Config
from core.observation import Observations
from protocol import constants as C
from protocol import keys, messages, payloads
from protocol.codec import Decoder, Encoder
from protocol.envelope import PayloadAuth, Sealer
from protocol.errors import ProtocolError
from protocol.runtime import Runtime
from protocol.signing import SigningKey

# A drone acts when the rest of its group and every other drone's gossip of the tick have come, or at the latest
# this long after the tick's first observation: in lockstep a share of the world's deadline for actions (an
# action after it is missed, and the world goes on without it), in realtime a fixed wait.  Only a drone that is
# gone should make the others wait it out: a busy machine delivers the gossip of a tick up to several hundred ms
# apart, and a missed batch changes the maps.
GOSSIP_DEADLINE_SHARE = 0.8
GOSSIP_WAIT_S = 1.0


class OwnDrone(Protocol):
    """One of this process's drones, as the gossip needs it (nodes.agent.Drone)."""

    enc: Encoder  # its MAVLink encoder
    sealer: Sealer  # its payload envelope


class PeerGossip:
    """One process's side of the gossip: its drones' publishers, the others' batches, the peer maps."""

    def __init__(self, mission: str, signing_key: SigningKey | None, auth: PayloadAuth,
                 count_rejected: Callable[[str], None], refused: Callable[[ProtocolError], None]) -> None:
        self.mission, self.auth = mission, auth
        self.count_rejected, self.refused = count_rejected, refused
        self.decoder = Decoder(signing_key=signing_key)
        self.signed = signing_key is not None
        self.cv = threading.Condition()  # Zenoh may call back from several threads; the decoder keeps replay state
        self.batches: dict[int, dict[int, Batch]] = {}  # send tick -> sender -> batch
        self.peer: GossipPeer | None = None  # None: not gossiping this mission
        self.wait_s = GOSSIP_WAIT_S
        self.publishers: dict[int, object] = {}
        self.sub = None

    def start(self, rt: Runtime, cfg: Config, seed: int, ids: Sequence[int], conf: dict,
              log: Callable[[str], None]) -> None:
        """Gossip this mission when its link says so: the peer maps of ``ids``, their publishers, everyone's."""
        with self.cv:
            self.batches = {}
        self.peer = None
        if cfg.link.mode != "gossip":
            return
        self.peer = GossipPeer(cfg, seed, ids, int(conf["drones"]), signed=self.signed)
        self.wait_s = (GOSSIP_DEADLINE_SHARE * float(conf["deadline_ms"]) / 1000.0
                       if conf.get("sync") == "lockstep" and "deadline_ms" in conf else GOSSIP_WAIT_S)
        if cfg.link.peer.get("smoke", cfg.link.smoke) > 0:
            log("peer smoke is applied in-process only: drones do not know the fire grid")
        block = zenoh.CongestionControl.BLOCK
        self.publishers = {i: rt.publisher(keys.drone_peer(self.mission, i), congestion_control=block) for i in ids}
        rt.declare_keys(keys.each(self.mission, keys.DRONE_PEER, int(conf["drones"])))  # cheap routes
        self.sub = rt.subscriber(keys.drones_peer(self.mission), self.on_peer)

    def stop(self, rt: Runtime) -> None:
        for h in (*self.publishers.values(), self.sub):
            if h is not None:
                rt.release(h)
        self.publishers, self.sub = {}, None

    def wake(self) -> None:
        """The mission ended: a drone waiting for gossip stops waiting."""
        with self.cv:
            self.cv.notify_all()

    def on_peer(self, sample) -> None:
        """A gossip batch of another drone: checked (keys, envelope, MAVLink, signing) and kept for its tick."""
        key = str(sample.key_expr)
        try:
            sender = keys.parse(key).id
        except ProtocolError as err:
            self.count_rejected(err.reason)
            return
        try:
            _, payload = self.auth.open(key, sample.payload.to_bytes(), senders=(sender,))
        except ProtocolError as err:
            self.refused(err)
            return
        try:
            frames, over = payloads.decode_gossip_batch(payload)
        except ProtocolError as err:
            self.count_rejected(err.reason)
            return
        if self.peer is None or sender in self.peer.row or not frames:
            return
        reports = []
        with self.cv:
            for f in frames:
                msg = self.decoder.try_decode(f, expected_sysid=sender, expected_compid=C.COMP_AGENT,
                                              allowed={C.MSG_MAP_GOSSIP})
                if msg is None:
                    return  # counted by the decoder
                reports.append(Report(int(msg.origin), int(msg.tick), int(msg.hops), int(msg.x), int(msg.y),
                                      int(msg.burning)))
            if reports[0].origin != sender or reports[0].hops != 0:
                self.count_rejected("bad_gossip")
                return
            self.batches.setdefault(reports[0].tick, {})[sender] = Batch(sender, reports, over)
            self.cv.notify_all()

    def exchange(self, obs: Observations, drones: Mapping[int, OwnDrone], live_drones: int,
                 ended: threading.Event, act_by: float) -> Observations:
        """Broadcast our drones' reports of the last tick, take everyone's (until ``act_by``, monotonic), and
        read our own maps.  ``drones``: each of ours by id."""
        g, s = self.peer, obs.tick - 1
        if s > g.last_tick:  # not a late part of a group already gossiped
            for b in g.outgoing(obs):
                d = drones[b.sender]
                frames = [messages.map_gossip_frame(d.enc, r.tick, r.origin, r.hops, r.x, r.y, r.burning)
                          for r in b.reports]
                batch = payloads.encode_gossip_batch(frames, b.over_bandwidth)
                self.publishers[b.sender].put(d.sealer.seal(keys.drone_peer(self.mission, b.sender), batch))
            with self.cv:
                while (len(self.batches.get(s, {})) + len(obs) < live_drones and not ended.is_set()
                       and time.monotonic() < act_by):
                    self.cv.wait(max(act_by - time.monotonic(), 0.001))
                got = self.batches.pop(s, {})
                for t in [t for t in self.batches if t < s]:
                    self.count_rejected("late_gossip")
                    del self.batches[t]
            for b in got.values():
                g.receive(b)
        return g.advance(obs)
