"""Gossip between drone processes (``link.mode = gossip`` in ``emberswarm run``): the peer link of
world.maps with the drone process as its adapter.  Pure: reports and batches in, batches out; the Zenoh
and MAVLink I/O is agent.process's.

Per tick ``t`` (a drone's observation of tick t is the state after step t - 1) each drone:
1. makes its report of tick ``s = t - 1`` from its observation (cell + detected burning cells);
2. broadcasts a batch for ``s``: that report, then the reports it learned last time (up to
   ``link.gossip_hops`` broadcasts in all), cut to the peer bandwidth;
3. takes every batch sent at ``s`` (the process waits for one per live drone): the *receiver* applies the
   link model to each report, keyed exactly as the in-process simulator keys it (sender, receiver, tick,
   report), so both drop the same messages; range is measured between the two drones' cells at ``s``;
4. advances its own map (Eq. 4) by its report and the reports that arrived, and reads its patches there.
Smoke needs the fire grid, which drones do not have: ``peer.smoke`` applies in-process only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.config import Config
from core.observation import Observations
from protocol.link import LinkStats, direction_params, draw, frame_bytes
from protocol.observation_codec import pack_masks, unpack_masks
from world.maps import OwnMaps, gossip_horizon
from world.reports import Reports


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
    """The gossip state of the drones of one process (ids ``ids`` of a mission of ``n_drones``)."""

    def __init__(self, cfg: Config, seed: int, ids: list[int], n_drones: int, signed: bool = False) -> None:
        self.cfg, self.seed, self.ids, self.n = cfg, int(seed), list(ids), int(n_drones)
        self.row = {d: k for k, d in enumerate(self.ids)}
        self.params = direction_params(cfg.link, "peer")
        self.hops = cfg.link.gossip_hops
        self.horizon = gossip_horizon(self.params, self.hops)
        self.maps = OwnMaps(cfg, len(self.ids))
        self.stats = LinkStats(drones=len(self.ids))
        self.bytes = frame_bytes("peer", signed)
        self.known: list[set[tuple[int, int]]] = [set() for _ in self.ids]
        self.fresh: dict[int, list[Report]] = {}
        self.cell: dict[int, dict[int, tuple[int, int]]] = {}  # send tick -> drone id -> its cell
        self.own: dict[int, dict[int, Report]] = {}  # send tick -> drone id -> its report
        self.flight: list[tuple[int, int, Report, int]] = []  # (arrive, receiver id, report, sent)

    def _slot(self, r: Report) -> int:
        """The report's place in the in-process ring: learned reports are taken in this order."""
        return (r.tick % self.horizon) * self.n + r.origin - 1

    def outgoing(self, obs: Observations) -> list[Batch]:
        """Step 1-2 for the drones in ``obs`` (tick t >= 1): their batches for tick t - 1."""
        s = obs.tick - 1
        out = []
        burning = pack_masks(obs.burning)
        for k, d in enumerate(obs.drone_id.tolist()):
            own = Report(d, s, 0, int(obs.x[k]), int(obs.y[k]), burning[k])
            self.own.setdefault(s, {})[d] = own
            self.cell.setdefault(s, {})[d] = (own.x, own.y)
            self.known[self.row[d]].add((d, s))
            queue = [own, *self.fresh.pop(d, [])]
            cap = self.params.bandwidth or len(queue)
            out.append(Batch(d, queue[:cap], len(queue) - min(cap, len(queue))))
        return out

    def receive(self, batch: Batch) -> None:
        """Step 3 for one batch: every drone of ours in range of the sender draws each report."""
        p, st, s = self.params, self.stats, batch.tick
        sx, sy = batch.reports[0].x, batch.reports[0].y
        for d, (x, y) in self.cell.get(s, {}).items():
            if d == batch.sender or (p.range > 0 and (x - sx) ** 2 + (y - sy) ** 2 > p.range ** 2):
                continue
            st.sent += len(batch.reports) + batch.over_bandwidth
            st.over_bandwidth += batch.over_bandwidth
            st.dropped += batch.over_bandwidth
            st.bytes += len(batch.reports) * self.bytes
            serial = np.array([r.tick * 256 + r.origin - 1 for r in batch.reports], dtype=np.int64)
            ok, delay = draw(p, self.seed, "peer", s, batch.sender, d, serial)
            st.dropped += int((~ok).sum())
            for r, good, late in zip(batch.reports, ok.tolist(), delay.tolist(), strict=True):
                if good:
                    self.flight.append((s + late, d, Report(r.origin, r.tick, r.hops + 1, r.x, r.y, r.burning), s))

    def advance(self, obs: Observations) -> Observations:
        """Step 4 after every batch of tick t - 1 was received: the drones' maps, then ``obs`` read there."""
        s = obs.tick - 1
        if s >= 0:
            self._learn_and_step(s)
        rows = np.array([self.row[d] for d in obs.drone_id.tolist()], dtype=np.int64)
        return self.maps.read(obs, rows)

    def _learn_and_step(self, s: int) -> None:
        st = self.stats
        st.ticks += 1
        due = [f for f in self.flight if f[0] <= s]
        self.flight = [f for f in self.flight if f[0] > s]
        learned: list[tuple[int, int, Report]] = []  # (receiver row, slot, report)
        for arrive, d, r, sent in due:
            st.delivered += 1
            st.late += int(arrive > sent)
            st.add_delay(arrive - sent)
            k = self.row[d]
            if r.tick > s - self.horizon and (r.origin, r.tick) not in self.known[k]:
                self.known[k].add((r.origin, r.tick))
                learned.append((k, self._slot(r), r))
        learned.sort(key=lambda e: (e[0], e[1]))
        for k, _, r in learned:
            if r.hops < self.hops:
                self.fresh.setdefault(self.ids[k], []).append(r)
        own = sorted(self.own.pop(s, {}).values(), key=lambda r: r.origin)
        rows = [(self.row[r.origin], r, 0) for r in own] + [(k, r, s - r.tick) for k, _, r in learned]
        if rows:
            reports = Reports(np.array([r.tick for _, r, _ in rows], dtype=np.int64),
                              np.array([k for k, _, _ in rows], dtype=np.int64),
                              np.array([r.x for _, r, _ in rows], dtype=np.int64),
                              np.array([r.y for _, r, _ in rows], dtype=np.int64),
                              unpack_masks([r.burning for _, r, _ in rows]))
            self.maps.step(reports, reports.drone, np.array([a for _, _, a in rows], dtype=np.float64))
        else:
            self.maps.step(Reports.empty(), np.zeros(0, dtype=np.int64), np.zeros(0))
        for old in [t for t in self.cell if t < s - self.horizon]:
            del self.cell[old]
        for known in self.known:
            known.difference_update({e for e in known if e[1] <= s - self.horizon})

    def finish(self) -> dict:
        self.stats.in_flight = len(self.flight)
        return {**self.stats.to_dict(), "ticks": self.stats.ticks, "drones": self.stats.drones}
