"""Whose pheromone map a drone reads: the three map modes over the link model (comms.link).

- ``shared`` (the paper): the world owns one map.  Each tick every drone's map report goes *up*; the
  world adds the reports that arrive (late ones when they arrive) to its map.  The world sends every
  drone its 5x5 patches *down*; a drone whose patch did not arrive reads its own map, which holds its own
  deposits (Eq. 4 applied to them) and the last patches that did arrive, written over it.
- ``local``: no messages; each drone's map holds only its own deposits.
- ``gossip``: no central map; each drone broadcasts its reports to the drones in range (*peer*), which
  add them to their own maps and pass them on, up to ``link.gossip_hops`` transmissions in all.  A report
  heard ``a`` ticks after it was made adds its deposits times ``evap ** a`` (the evaporation it missed;
  the diffusion it missed is not replayed).

The world's own map (``state.rho_*``) is what policies read only in ``shared`` mode; in ``local`` and
``gossip`` it still receives every deposit, as the reference of what a perfect shared map would hold.
With a perfect link, ``shared`` reads exactly the world's map, so results equal those without a link bit
for bit.  Everything here is deterministic (counter-based draws, comms.link); no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from core.cells import BURNING
from core.config import Config
from core.observation import PATCH_RADIUS, Observations, quantise_rho
from core.pheromone import EMPTY_BOX, diffuse_evaporate_stack, warm_kernel
from core.windows import window_index

from .gossip import Gossip
from .link import (
    DIRECTIONS,
    LinkParams,
    LinkStats,
    base_links,
    direction_params,
    draw,
    frame_bytes,
    link_points,
    smoke_on_line,
)
from .reports import Reports, report_deposits

if TYPE_CHECKING:  # the world's state and events, read duck-typed: comms sits below world
    from world.state import WorldState
    from world.step import StepEvents


@dataclass
class _Patches:
    """Down messages in flight: the world map's patches, as sent."""

    sent: int  # tick the patches were sent
    arrive: np.ndarray  # (M,) tick of arrival
    drone: np.ndarray  # (M,) receiver index
    cells: np.ndarray  # (M, 5, 5) flat cells
    valid: np.ndarray  # (M, 5, 5) in the grid
    fire: np.ndarray  # (M, 5, 5) float32 values
    cov: np.ndarray


class OwnMaps:
    """Every drone's own copy of the two pheromone fields (its memory), advanced by Eq. 4.

    Used by the in-process MapLink for all drones and by a drone process for its own drones (gossip over
    Zenoh), so both compute a drone's map the same way.  Rows are local indices 0..n-1.
    """

    def __init__(self, cfg: Config, n: int) -> None:
        self.cfg, self.n, self.grid = cfg, int(n), cfg.world.grid
        shape = (self.n, self.grid, self.grid)
        self.fire = np.zeros(shape, dtype=np.float32)  # map d is fire[d]
        self.cov = np.zeros(shape, dtype=np.float32)
        self.box_fire = np.tile(np.array(EMPTY_BOX, dtype=np.int64), (self.n, 1))  # where map d can be non-zero
        self.box_cov = self.box_fire.copy()
        warm_kernel()

    def step(self, reports: Reports, owner: np.ndarray, age: np.ndarray) -> None:
        """One tick of Eq. 4 on every map; report i adds its deposits to map ``owner[i]``, times
        ``evap ** age[i]`` (age 0: the full deposit)."""
        pc = self.cfg.pheromone
        fc, frow, cc, crow = report_deposits(reports, self.grid, pc.cov_deposit_radius)
        age = np.asarray(age, dtype=np.float64)
        f_amt = (pc.fire_deposit * pc.evap_fire ** age[frow]).astype(np.float32)
        c_amt = (pc.cov_deposit * pc.evap_cov ** age[crow]).astype(np.float32)
        reflect = pc.boundary == "reflecting"
        for fields, boxes, cells, amounts, rows, mu, evap in (
                (self.fire, self.box_fire, fc, f_amt, frow, pc.mu_fire, pc.evap_fire),
                (self.cov, self.box_cov, cc, c_amt, crow, pc.mu_cov, pc.evap_cov)):
            order, starts = _group_by_owner(owner[rows], self.n)
            diffuse_evaporate_stack(fields, boxes, cells[order], amounts[order], starts, mu, evap, pc.cap, reflect)

    def advance(self, own: Reports, own_rows: np.ndarray, learned: Reports | None = None,
                learned_rows: np.ndarray | None = None, t: int = 0) -> None:
        """One tick of the maps: row ``own_rows[i]`` adds report ``own[i]`` (its own, of tick ``t``) in
        full and row ``learned_rows[j]`` the learned report ``learned[j]`` (gossip) aged ``t - tick``.
        In-process (MapLink) and in a drone process (comms.peer) alike."""
        if learned is None or not len(learned):
            self.step(own, own_rows, np.zeros(len(own)))
            return
        self.step(Reports.concat([own, learned]), np.concatenate([own_rows, learned_rows]),
                  np.concatenate([np.zeros(len(own)), t - learned.tick]))

    def overwrite(self, drones: np.ndarray, cells: np.ndarray, valid: np.ndarray, fire: np.ndarray,
                  cov: np.ndarray) -> None:
        """Map ``drones[k]`` takes the values ``fire[k]``, ``cov[k]`` on its flat ``cells[k]`` where ``valid[k]``
        (patches of the world's map that arrived; each drone at most once), its boxes grown to hold them: one
        call for all of a tick's patches, as grow_box would grow each box on its own."""
        if len(drones) == 0:
            return
        rows = np.broadcast_to(np.asarray(drones, dtype=np.int64)[:, None, None], cells.shape)[valid]
        flat = cells[valid]
        self.fire.reshape(self.n, -1)[rows, flat] = fire[valid]
        self.cov.reshape(self.n, -1)[rows, flat] = cov[valid]
        big = np.int64(EMPTY_BOX[0])
        cy, cx = np.divmod(cells, self.grid)
        has = valid.any(axis=(1, 2))
        d = np.asarray(drones, dtype=np.int64)[has]
        v = valid[has]
        lo_y, hi_y = np.where(v, cy[has], big).min(axis=(1, 2)), np.where(v, cy[has], -1).max(axis=(1, 2))
        lo_x, hi_x = np.where(v, cx[has], big).min(axis=(1, 2)), np.where(v, cx[has], -1).max(axis=(1, 2))
        for boxes in (self.box_fire, self.box_cov):
            boxes[d, 0] = np.minimum(boxes[d, 0], lo_y)
            boxes[d, 1] = np.maximum(boxes[d, 1], hi_y)
            boxes[d, 2] = np.minimum(boxes[d, 2], lo_x)
            boxes[d, 3] = np.maximum(boxes[d, 3], hi_x)

    def read(self, obs: Observations, rows: np.ndarray) -> Observations:
        """``obs`` with its rho patches read from maps ``rows`` (one per observation row)."""
        flat, valid = window_index(obs.x, obs.y, PATCH_RADIUS, self.grid)
        rows = np.asarray(rows, dtype=np.int64)[:, None, None]
        fire_p = self.fire.reshape(self.n, -1)[rows, flat]
        cov_p = self.cov.reshape(self.n, -1)[rows, flat]
        fire_p[~valid] = 0.0  # outside the grid
        cov_p[~valid] = 0.0
        obs.rho_fire, obs.rho_cov = quantise_rho(fire_p), quantise_rho(cov_p)
        return obs


class MapLink:
    """The pheromone maps of one episode's drones and the link that feeds them."""

    def __init__(self, cfg: Config, seed: int, n_drones: int, signed: bool = False, peer: bool = True) -> None:
        """``peer = False``: the drones gossip themselves (drone processes, comms.peer), so in gossip mode
        this keeps no drone maps and the observations carry the world's (reference) patches."""
        self.cfg, self.seed, self.n = cfg, int(seed), int(n_drones)
        self.mode = cfg.link.mode
        self.peer = peer or self.mode != "gossip"
        self.params = {d: direction_params(cfg.link, d) for d in DIRECTIONS}
        self.stats = {d: LinkStats(drones=self.n) for d in DIRECTIONS}
        self.bytes = {d: frame_bytes(d, signed) for d in DIRECTIONS}
        self.grid = cfg.world.grid
        # A perfect down link delivers the world's patch every tick: the drone's own map is never read.
        self.own_maps = self.peer and (self.mode != "shared" or not self.params["down"].ideal)
        self.maps = OwnMaps(cfg, self.n) if self.own_maps else None
        self.up_queue: list[tuple[int, Reports]] = []
        self.down_queue: list[_Patches] = []
        self.gossip = Gossip(cfg, seed, np.arange(self.n), self.n, signed) if self.mode == "gossip" and self.peer \
            else None
        if self.gossip is not None:
            self.stats["peer"] = self.gossip.stats

    # ------------------------------------------------------------------ what the policies read
    def read(self, obs: Observations) -> Observations:
        """``obs`` with the rho patches read from each drone's own map (unchanged when those are the
        world's patches: shared mode over a perfect down link).  world.sensing.observe makes the
        observations; this only replaces what the drones read of the pheromone maps."""
        if not self.own_maps or len(obs) == 0:
            return obs
        return self.maps.read(obs, obs.drone_id - 1)

    # ------------------------------------------------------------------ up: reports to the world map
    def uplink(self, state: WorldState, reports: Reports) -> Reports:
        """The reports that reach the world's map this tick (the ``map_reports`` hook of world.step)."""
        if self.mode != "shared":
            return reports  # the reference map gets everything; nothing travels
        p, st, t = self.params["up"], self.stats["up"], state.tick
        if p.ideal:  # every report arrives now: the step keeps the deposits it already has
            n = len(reports)
            st.sent += n
            st.delivered += n
            st.bytes += n * self.bytes["up"]
            st.add_delay(0, n)
            return reports
        sender = reports.drone
        linked, smoke = self._base_link(p, state, sender)
        ok, delay = draw(p, self.seed, "up", t, sender + 1, 0, 0, smoke)
        ok &= linked
        st.sent += len(reports)
        st.out_of_range += int((~linked).sum())
        st.dropped += int((~ok).sum())
        st.bytes += int(linked.sum()) * self.bytes["up"]
        now = ok & (delay == 0)
        for late in np.unique(delay[ok & (delay > 0)]).tolist():
            self.up_queue.append((t + late, reports.rows(np.flatnonzero(ok & (delay == late)))))
        arrived = [r for when, r in self.up_queue if when == t]
        self.up_queue = [(when, r) for when, r in self.up_queue if when != t]
        st.delivered += int(now.sum()) + sum(len(r) for r in arrived)
        st.late += sum(len(r) for r in arrived)
        st.add_delays(np.concatenate([np.zeros(int(now.sum()), dtype=np.int64)]
                                     + [t - r.tick for r in arrived]))
        delivered = reports.rows(np.flatnonzero(now))
        return Reports.concat([delivered, *arrived]) if arrived else delivered

    def _base_link(self, p: LinkParams, state: WorldState, drones: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(linked, burning cells on the line of sight) of ``drones`` to the base, directly or via relays."""
        linked = np.ones(drones.size, dtype=bool)
        smoke = np.zeros(drones.size, dtype=np.int64)
        if p.range > 0 or p.smoke > 0:
            d = self.cfg.drones
            parent = base_links(state.x, state.y, state.alive, d.base_x, d.base_y, p.range)[drones]
            linked = parent != -2
            if p.smoke > 0:
                lx, ly = link_points(parent, state.x, state.y, d.base_x, d.base_y)
                smoke = smoke_on_line(state.cells, state.x[drones], state.y[drones], lx, ly, BURNING)
        return linked, smoke

    # ------------------------------------------------------------------ after the world's step
    def after_step(self, state: WorldState, events: StepEvents) -> None:
        """Advance the drones' maps by one tick: own deposits, gossip, and the world's patches (down)."""
        t = events.tick
        for s in self.stats.values():
            s.ticks += 1
        heard = self._gossip(state, events.reports, t) if self.gossip is not None else None
        if self.own_maps:
            learned, learner = heard if heard is not None else (None, None)
            self.maps.advance(events.reports, events.reports.drone, learned, learner, t)
        if self.mode == "shared" and self.own_maps:
            self._downlink(state, t)
        elif self.mode == "shared":  # a perfect down link: every patch arrives at once (read from the world map)
            live = int(state.alive.sum())
            st = self.stats["down"]
            st.sent += live
            st.delivered += live
            st.bytes += live * self.bytes["down"]
            st.add_delay(0, live)

    def finish(self) -> dict:
        """The ``link`` object of results.json: per direction sent/delivered/dropped/late/bytes."""
        self.stats["up"].in_flight = sum(len(r) for _, r in self.up_queue)
        self.stats["down"].in_flight = sum(int(q.drone.size) for q in self.down_queue)
        if self.gossip is not None:
            self.stats["peer"].in_flight = self.gossip.in_flight()
        return {d: self.stats[d].to_dict() for d in DIRECTIONS}

    def _gossip(self, state: WorldState, own: Reports, t: int) -> tuple[Reports, np.ndarray]:
        """This tick's gossip among all the drones (comms.gossip): the reports each learned, and who."""
        g = self.gossip
        b = g.broadcast(t, own)
        cells = state.cells

        def smoke(x0, y0, x1, y1):
            return smoke_on_line(cells, x0.astype(np.float64), y0.astype(np.float64), x1.astype(np.float64),
                                 y1.astype(np.float64), BURNING)

        g.receive(t, b, own.drone, own.x, own.y, smoke)
        return g.learn(t)

    # ------------------------------------------------------------------ down: the world's patches
    def _downlink(self, state: WorldState, t: int) -> None:
        p, st = self.params["down"], self.stats["down"]
        live = np.flatnonzero(state.alive)
        linked, smoke = self._base_link(p, state, live)
        ok, delay = draw(p, self.seed, "down", t, 0, live + 1, 0, smoke)
        ok &= linked
        st.sent += int(live.size)
        st.out_of_range += int((~linked).sum())
        st.dropped += int((~ok).sum())
        st.bytes += int(linked.sum()) * self.bytes["down"]
        who = live[ok]
        flat, valid = window_index(state.x[who], state.y[who], PATCH_RADIUS, self.grid)
        self.down_queue.append(_Patches(t, t + delay[ok], who, flat, valid, state.rho_fire.reshape(-1)[flat],
                                        state.rho_cov.reshape(-1)[flat]))
        kept = []
        for q in self.down_queue:
            due = q.arrive == t
            self.maps.overwrite(q.drone[due], q.cells[due], q.valid[due], q.fire[due], q.cov[due])
            st.delivered += int(due.sum())
            st.add_delays(np.full(int(due.sum()), t - q.sent, dtype=np.int64))
            if t > q.sent:
                st.late += int(due.sum())
            rest = ~due
            if rest.any():
                kept.append(_Patches(q.sent, q.arrive[rest], q.drone[rest], q.cells[rest], q.valid[rest],
                                     q.fire[rest], q.cov[rest]))
        self.down_queue = kept


def _group_by_owner(owner: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(order, starts): ``owner[order]`` is grouped by owner 0..n-1, each group in its original order;
    group d is ``order[starts[d]:starts[d + 1]]``."""
    order = np.argsort(owner, kind="stable")
    return order, np.searchsorted(owner[order], np.arange(n + 1))
