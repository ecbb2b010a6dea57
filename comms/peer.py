"""Gossip between drone processes (``link.mode = gossip`` in ``emberswarm run``): the gossip model of
comms.gossip, the same one the in-process simulator runs, for the drones of one process.  Pure: reports
and batches in, batches out; the Zenoh and MAVLink I/O is nodes.agent's.

Per tick ``t`` (a drone's observation of tick t is the state after step t - 1) the process:
1. makes its drones' reports of tick ``s = t - 1`` from their observations (cell + detected burning cells)
   and their broadcasts (:meth:`GossipPeer.outgoing`), one batch per drone;
2. takes every other drone's batch of ``s`` (the process waits for one per live drone);
3. lets the model draw, learn and advance its drones' maps (:meth:`GossipPeer.advance`).
Smoke needs the fire grid, which drones do not have: ``peer.smoke`` applies in-process only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.config import Config
from core.observation import Observations

from .gossip import Broadcasts, Gossip
from .maps import OwnMaps
from .reports import Reports


@dataclass(frozen=True)
class Report:
    """One map report as gossip carries it (EMBER_MAP_GOSSIP)."""

    origin: int  # drone id that made it
    tick: int  # tick it was made
    hops: int  # broadcasts it went through before this one
    x: int
    y: int
    burning: int  # 49-bit mask


@dataclass
class Batch:
    """What one drone broadcasts in one tick: its own report first (so its cell is the sender's)."""

    sender: int
    reports: list[Report]
    over_bandwidth: int = 0

    @property
    def tick(self) -> int:
        return self.reports[0].tick


class GossipPeer:
    """The gossip of the drones of one process (ids ``ids`` of a mission of ``n_drones``): comms.gossip's
    model for those drones, their own maps, and the conversion of broadcasts to and from wire batches."""

    def __init__(self, cfg: Config, seed: int, ids: list[int], n_drones: int, signed: bool = False) -> None:
        self.ids = list(ids)
        self.row = {d: k for k, d in enumerate(self.ids)}
        self.model = Gossip(cfg, seed, np.asarray(self.ids, dtype=np.int64) - 1, n_drones, signed)
        self.maps = OwnMaps(cfg, len(self.ids))
        self.stats = self.model.stats
        self.own = Reports.empty()  # our drones' reports of the tick being gossiped
        self.heard: list[Broadcasts] = []  # that tick's broadcasts, ours first
        self.last_tick = -1  # the last tick gossiped: a late part of an older group only reads its maps

    def outgoing(self, obs: Observations) -> list[Batch]:
        """Steps 1-2 for the drones in ``obs`` (tick t >= 1): their batches for tick t - 1.  Our own drones
        hear them without the network."""
        s = obs.tick - 1
        if s <= self.last_tick:
            return []
        self.own = Reports(np.full(len(obs), s, dtype=np.int64), obs.drone_id - 1, obs.x, obs.y, obs.burning)
        b = self.model.broadcast(s, self.own)
        self.heard = [b]
        return [_to_batch(b.of_sender(d)) for d in self.own.drone.tolist()]

    def receive(self, batch: Batch) -> None:
        """Step 3 for one batch of another process's drone."""
        self.heard.append(_from_batch(batch))

    def advance(self, obs: Observations) -> Observations:
        """Step 4 after every batch of tick t - 1 was received: the drones' maps, then ``obs`` read there."""
        s = obs.tick - 1
        if s > self.last_tick:
            self.last_tick = s
            own, g = self.own, self.model
            g.receive(s, Broadcasts.concat(self.heard), own.drone, own.x, own.y)
            learned, learner = g.learn(s)
            self.stats.ticks += 1
            self.maps.advance(own, g.row[own.drone], learned, g.row[learner], s)
            self.heard = []
        rows = np.array([self.row[d] for d in obs.drone_id.tolist()], dtype=np.int64)
        return self.maps.read(obs, rows)

    def finish(self) -> dict:
        self.stats.in_flight = self.model.in_flight()
        return {**self.stats.to_dict(), "ticks": self.stats.ticks, "drones": self.stats.drones}


def _to_batch(b: Broadcasts) -> Batch:
    """One sender's broadcasts as the wire carries them (ids, not world indices)."""
    reports = [Report(o + 1, t, h, x, y, bits) for o, t, h, x, y, bits in
               zip(*(getattr(b, f).tolist() for f in ("origin", "tick", "hops", "x", "y", "burning")), strict=True)]
    return Batch(int(b.senders[0]) + 1, reports, int(b.over[0]))


def _from_batch(batch: Batch) -> Broadcasts:
    r = batch.reports
    col = {f: np.array([getattr(x, f) for x in r], dtype=np.int64) for f in ("origin", "tick", "hops", "x", "y")}
    sender = batch.sender - 1
    return Broadcasts(np.full(len(r), sender, dtype=np.int64), col["origin"] - 1, col["tick"], col["hops"], col["x"],
                      col["y"], np.array([x.burning for x in r], dtype=np.uint64),
                      np.array([sender], dtype=np.int64), col["x"][:1], col["y"][:1],
                      np.array([batch.over_bandwidth], dtype=np.int64))
