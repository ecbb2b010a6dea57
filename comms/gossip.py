"""The gossip model (``link.mode = gossip``): drones pass their map reports to the drones in range.

One model for both runs.  In-process, comms.maps.MapLink holds one :class:`Gossip` for every drone; in
``emberswarm run`` each drone process holds one for its own drones (comms.peer; nodes.agent carries the
broadcasts over Zenoh).  Per tick ``t``, for the drones it simulates:

1. :meth:`Gossip.broadcast` - each live drone broadcasts its report of tick ``t`` and then the reports it
   learned in the tick before (those that have not yet made ``link.gossip_hops`` transmissions), cut to
   ``peer.bandwidth`` (the rest is counted as over bandwidth);
2. :meth:`Gossip.receive` - every broadcast of the tick, from every drone, reaches each of our live drones
   in range; the link model draws loss and latency per (report, receiver), keyed by sender, receiver, tick
   and report, so the in-process run and the processes drop the same messages;
3. :meth:`Gossip.learn` - what arrives now; a report a drone did not know yet is learned (its map adds it)
   and passed on next tick.  Reports older than the horizon (:func:`gossip_horizon`) are never learned.

Ties are broken by drone index, never by arrival order over the network: broadcasts are taken sorted by
sender.  Pure and deterministic (counter-based draws, comms.link); no I/O.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core.config import Config
from protocol.observation_codec import pack_masks, unpack_masks

from .link import LinkParams, LinkStats, direction_params, draw, frame_bytes
from .reports import Reports

_I64 = np.int64
Smoke = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]  # (x0, y0, x1, y1) -> cells


def gossip_horizon(peer: LinkParams, hops: int) -> int:
    """Ticks a gossiped report can still arrive: at most ``hops`` transmissions of at most latency + jitter
    ticks each, plus the tick each relay holds it."""
    return hops * (peer.latency + peer.jitter + 1) + 1


@dataclass
class Broadcasts:
    """The gossip messages of some drones in one tick (what EMBER_MAP_GOSSIP batches carry).

    Per message (a report as one sender transmits it): ``sender``, ``origin`` (the drone that made the
    report), ``tick`` (when it was made), ``hops`` (transmissions before this one), ``x``, ``y`` and the
    ``burning`` bit field.  Per sender: ``senders``, their cells ``sx``/``sy`` and ``over``, the reports it
    could not send for the bandwidth.  Drones are world indices (id - 1)."""

    sender: np.ndarray
    origin: np.ndarray
    tick: np.ndarray
    hops: np.ndarray
    x: np.ndarray
    y: np.ndarray
    burning: np.ndarray  # uint64
    senders: np.ndarray
    sx: np.ndarray
    sy: np.ndarray
    over: np.ndarray

    MESSAGE = ("sender", "origin", "tick", "hops", "x", "y", "burning")
    SENDER = ("senders", "sx", "sy", "over")

    @staticmethod
    def concat(parts: list[Broadcasts]) -> Broadcasts:
        return Broadcasts(*(np.concatenate([getattr(p, f) for p in parts])
                            for f in Broadcasts.MESSAGE + Broadcasts.SENDER))

    def of_sender(self, drone: int) -> Broadcasts:
        m, s = self.sender == drone, self.senders == drone
        return Broadcasts(*(getattr(self, f)[m] for f in self.MESSAGE), *(getattr(self, f)[s] for f in self.SENDER))


class Gossip:
    """The gossip state of drones ``ids`` (world indices) of a mission of ``n`` drones."""

    def __init__(self, cfg: Config, seed: int, ids: np.ndarray, n: int, signed: bool = False) -> None:
        self.seed, self.n = int(seed), int(n)
        self.ids = np.asarray(ids, dtype=_I64)
        self.row = np.full(self.n, -1, dtype=_I64)  # world index -> our row (-1: not ours)
        self.row[self.ids] = np.arange(self.ids.size)
        self.params = direction_params(cfg.link, "peer")
        self.hops = cfg.link.gossip_hops
        self.horizon = gossip_horizon(self.params, self.hops)
        self.bytes = frame_bytes("peer", signed)
        self.stats = LinkStats(drones=int(self.ids.size))
        self.known = np.zeros((self.ids.size, self.horizon * self.n), dtype=bool)  # row -> report slot
        z = np.zeros(0, dtype=_I64)
        self.fresh = {f: z for f in ("holder", "origin", "tick", "hops", "x", "y")}  # learned, to pass on
        self.fresh["burning"] = np.zeros(0, dtype=np.uint64)
        self.flight = {f: z for f in ("arrive", "to", "origin", "tick", "hops", "x", "y", "sent")}
        self.flight["burning"] = np.zeros(0, dtype=np.uint64)

    def _slot(self, origin: np.ndarray, tick: np.ndarray) -> np.ndarray:
        return (tick % self.horizon) * self.n + origin

    def broadcast(self, t: int, own: Reports) -> Broadcasts:
        """Step 1: the broadcasts of our live drones, whose reports of tick ``t`` are ``own``."""
        n, h = self.n, self.horizon
        row = t % h
        self.known[:, row * n:(row + 1) * n] = False  # that ring row now holds the reports of tick t
        mine = self.row[own.drone]
        self.known[mine, self._slot(own.drone, own.tick)] = True
        bits = np.asarray(pack_masks(own.burning), dtype=np.uint64)
        f = self.fresh
        holder = np.concatenate([own.drone, f["holder"]])
        cols = {"origin": np.concatenate([own.drone, f["origin"]]), "tick": np.concatenate([own.tick, f["tick"]]),
                "hops": np.concatenate([np.zeros(len(own), dtype=_I64), f["hops"]]),
                "x": np.concatenate([own.x, f["x"]]), "y": np.concatenate([own.y, f["y"]]),
                "burning": np.concatenate([bits, f["burning"]])}
        keep = np.isin(holder, own.drone)  # a drone lost since it learned a report passes nothing on
        order = np.flatnonzero(keep)[np.argsort(holder[keep], kind="stable")]
        holder = holder[order]
        first = np.searchsorted(holder, holder, side="left")
        rank = np.arange(holder.size) - first
        bw = self.params.bandwidth
        within = rank < bw if bw > 0 else np.ones(holder.size, dtype=bool)
        sel = order[within]
        over = np.bincount(self.row[holder[~within]], minlength=self.ids.size)[mine]
        self.fresh = {k: v[:0] for k, v in self.fresh.items()}
        return Broadcasts(holder[within], *(cols[k][sel] for k in ("origin", "tick", "hops", "x", "y", "burning")),
                          own.drone.copy(), own.x.copy(), own.y.copy(), over.astype(_I64))

    def receive(self, t: int, b: Broadcasts, rx: np.ndarray, rx_x: np.ndarray, rx_y: np.ndarray,
                smoke: Smoke | None = None) -> None:
        """Step 2: the broadcasts ``b`` of tick ``t`` (every drone's) reach our live drones ``rx`` (world
        indices, at cells ``rx_x``, ``rx_y``) that are in range.  ``smoke``: the burning cells on the line
        between two cells (in-process only: drone processes have no fire grid)."""
        p, st = self.params, self.stats
        so = np.argsort(b.senders, kind="stable")
        senders, sx, sy, over = b.senders[so], b.sx[so], b.sy[so], b.over[so]
        mo = np.argsort(b.sender, kind="stable")
        cols = {f: getattr(b, f)[mo] for f in Broadcasts.MESSAGE}
        rx = np.asarray(rx, dtype=_I64)
        in_range = senders[:, None] != rx[None, :]
        if p.range > 0:
            dx = sx[:, None].astype(np.float64) - rx_x[None, :]
            dy = sy[:, None].astype(np.float64) - rx_y[None, :]
            in_range &= dx * dx + dy * dy <= p.range**2
        n_over = int((in_range * over[:, None]).sum())
        st.sent += n_over
        st.over_bandwidth += n_over
        st.dropped += n_over
        msg, to = np.nonzero(in_range[np.searchsorted(senders, cols["sender"])])
        st.sent += int(msg.size)
        st.bytes += int(msg.size) * self.bytes
        if not msg.size:
            return
        frm = cols["sender"][msg]
        receiver = rx[to]
        smoke_cells = 0
        if smoke is not None and p.smoke > 0:
            k = np.searchsorted(senders, frm)
            smoke_cells = smoke(sx[k], sy[k], rx_x[to], rx_y[to])
        serial = cols["tick"][msg] * 256 + cols["origin"][msg]
        ok, delay = draw(p, self.seed, "peer", t, frm + 1, receiver + 1, serial, smoke_cells)
        st.dropped += int((~ok).sum())
        new = {"arrive": t + delay[ok], "to": receiver[ok], "hops": cols["hops"][msg][ok] + 1,
               "sent": np.full(int(ok.sum()), t, dtype=_I64),
               **{k: cols[k][msg][ok] for k in ("origin", "tick", "x", "y", "burning")}}
        self.flight = {k: np.concatenate([v, new[k]]) for k, v in self.flight.items()}

    def learn(self, t: int) -> tuple[Reports, np.ndarray]:
        """Step 3: what arrives at tick ``t``; returns the reports our drones learned (``drone`` = the
        report's origin) and the world index of the drone that learned each, ordered by (learner, slot)."""
        st, fl = self.stats, self.flight
        due = fl["arrive"] <= t  # a drone process may have skipped a tick (its group timed out)
        a = {k: v[due] for k, v in fl.items()}
        self.flight = {k: v[~due] for k, v in fl.items()}
        waited = a["arrive"] - a["sent"]
        st.delivered += int(due.sum())
        st.late += int((waited > 0).sum())
        st.add_delays(waited)
        slot = self._slot(a["origin"], a["tick"])
        rows = self.row[a["to"]]
        new = (a["tick"] > t - self.horizon) & ~self.known[rows, slot]
        key = rows[new] * (self.horizon * self.n) + slot[new]
        _, first = np.unique(key, return_index=True)  # sorted by (learner, slot); ties: the earliest in flight
        idx = np.flatnonzero(new)[first]
        self.known[rows[idx], slot[idx]] = True
        learned = {k: v[idx] for k, v in a.items()}
        relay = learned["hops"] < self.hops
        self.fresh = {"holder": learned["to"][relay],
                      **{k: learned[k][relay] for k in ("origin", "tick", "hops", "x", "y", "burning")}}
        reports = Reports(learned["tick"], learned["origin"], learned["x"], learned["y"],
                          unpack_masks(learned["burning"]) if idx.size else np.zeros((0, 7, 7), dtype=bool))
        return reports, learned["to"]

    def in_flight(self) -> int:
        return int(self.flight["arrive"].size)
