"""The pure world step: ``step(state, actions, seed) -> (state, events)``.

One tick, in this order (each stage sees the result of the previous one):
  1. drops   - at the drones' current cells, i.e. where the policy looked: a drop needs payload > 0,
               an expired cooldown and a burning cell in the suppression window; it extinguishes every
               burning cell of that window (state 3).  A drop request without fire in range is ignored.
  2. moves   - returning drones fly toward the base whatever the policy said; occupancy is resolved
               by world.drones.resolve_moves; battery drains per move or per hover.
  3. fire    - spread and burn-out (world.fire.fire_step).
  4. sensing - the sensing window marks cells seen; every detected burning cell receives a fire
               deposit, every drone's cell a coverage deposit.
  5. fields  - Eq. 4 on both pheromone fields with those deposits, capped.
  6. reward  - per drone (world.reward).
  7. modes   - return-to-base on low battery or empty payload; refuel and reload inside the base.
``seed`` is the episode seed, the key of the counter-based fire draws: same state, same actions and
same seed give the same result.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from comms.reports import Reports, report_deposits
from core.actions import MODE_HOLD, MODE_RETURN, MODE_SEARCH, MODE_SUPPRESS, STAY, Actions
from core.pheromone import diffuse_evaporate
from core.windows import gather, inner, window_index

from . import fire
from .drones import resolve_moves, toward, update_modes
from .reward import reward as reward_fn
from .reward import team_charge
from .sensing import SENSE_RADIUS, detect_mask, drones_in_windows
from .state import WorldState


@dataclass
class StepEvents:
    """What happened in one tick (counts for metrics, per-drone flags for logs and rewards)."""

    tick: int  # the tick that was simulated
    ignited: int  # cells that caught fire
    extinguished: int  # burning cells put out by drops
    drops: int  # balls used
    burning: int  # cells burning after the tick
    newly_seen: int  # cells seen for the first time
    dropped: np.ndarray  # (D,) bool
    put_out_by: np.ndarray  # (D,) int: burning cells in each dropping drone's window, put out (overlaps count twice)
    detected: np.ndarray  # (D,) bool: fire in the sensing window after the tick
    blocked: np.ndarray  # (D,) bool: move refused by occupancy
    off_grid: np.ndarray  # (D,) bool: move refused at the boundary
    serviced: np.ndarray  # (D,) bool: refuelled and reloaded at the base
    fire_deposits: np.ndarray  # flat indices of the cells that received a fire deposit (one per detection)
    reports: Reports  # this tick's map reports of the live drones (what each drone deposited)
    reward_inputs: dict = field(default_factory=dict)  # world.reward.reward's per-drone inputs


def step(state: WorldState, actions: Actions, seed: int, inplace: bool = False,
         map_reports: Callable[[WorldState, Reports], Reports] | None = None) -> tuple[WorldState, StepEvents]:
    """One tick.  ``map_reports`` (the link, comms.maps) turns this tick's map reports into those that
    reach the world's map now (some lost, some late ones from earlier ticks); None = a perfect link."""
    s = state if inplace else state.copy()
    cfg = s.static.cfg
    dcfg, pcfg = cfg.drones, cfg.pheromone
    n, nd = s.grid, s.n_drones
    actions.validate(nd)
    cells_flat = s.cells.reshape(-1)

    # 1. drops (windows only for the drones that may drop: most ticks none asks); a holding drone drops nothing
    holding = s.mode == MODE_HOLD
    can_drop = actions.drop & s.alive & (s.payload > 0) & (s.cooldown == 0) & ~holding
    put_out = np.zeros(0, dtype=np.int64)
    put_out_by = np.zeros(nd, dtype=np.int64)  # burning cells in each dropping drone's window
    if can_drop.any():
        who = np.flatnonzero(can_drop)
        sflat, svalid = window_index(s.x[who], s.y[who], dcfg.suppress_radius, n)
        burning_near = (cells_flat[sflat] == fire.BURNING) & svalid
        in_range = burning_near.any(axis=(1, 2))
        can_drop[who[~in_range]] = False
        put_out_by[who] = burning_near.sum(axis=(1, 2))
        put_out = np.unique(sflat[in_range][burning_near[in_range]])
        cells_flat[put_out] = fire.BURNED
        s.fuel_left.reshape(-1)[put_out] = 0
        s.payload[can_drop] -= 1
        s.cooldown[can_drop] = dcfg.cooldown_ticks

    # 2. moves
    returning = s.mode == MODE_RETURN
    move = actions.move
    if returning.any():
        move = np.where(returning, toward(s.x, s.y, dcfg.base_x, dcfg.base_y), move)
    if holding.any():
        move = np.where(holding, STAY, move)
    nx, ny, off_grid, blocked = resolve_moves(s.x, s.y, move, s.alive, n)
    moved = (nx != s.x) | (ny != s.y)
    s.battery -= np.where(moved, dcfg.move_cost, dcfg.hover_cost) * s.alive
    s.x, s.y = nx, ny

    # 3. fire
    ignited, burning_after = fire.fire_step(s.cells, s.fuel_left, s.static.spread_prob, s.static.burn_ticks, seed,
                                            s.tick)
    s.ignited_total += int(ignited.size)

    # 4. sensing and deposits (lost drones sense nothing).  One window wide enough for the detection window,
    # the seen footprint and the reward window; the narrower ones are its centred parts.
    fr, rr = dcfg.seen_radius, cfg.reward.window_radius
    wide, wide_valid = window_index(s.x, s.y, max(SENSE_RADIUS, fr, rr), n)
    wide_valid = wide_valid & s.alive[:, None, None]
    flat, valid = inner(wide, SENSE_RADIUS), inner(wide_valid, SENSE_RADIUS)
    seen_before = gather(s.seen, wide, wide_valid, True)
    fresh = ~seen_before & wide_valid
    newly_in_window = inner(fresh, min(fr, rr)).sum(axis=(1, 2))  # what the footprint reveals, in the window
    already_in_window = inner(seen_before & wide_valid, rr).sum(axis=(1, 2))
    seen_flat = s.seen.reshape(-1)
    fresh_cells = np.sort(inner(wide, fr)[inner(fresh, fr)])  # overlapping footprints repeat cells
    seen_flat[fresh_cells] = True
    newly_seen = int(np.count_nonzero(fresh_cells[1:] != fresh_cells[:-1])) + 1 if fresh_cells.size else 0
    burning_seen = (cells_flat[flat] == fire.BURNING) & valid & detect_mask(dcfg.detect_radius)
    detected = burning_seen.any(axis=(1, 2))
    fire_cells = flat[burning_seen]
    cr = pcfg.cov_deposit_radius
    cov_cells = inner(flat, cr)[inner(valid, cr)]
    live = np.flatnonzero(s.alive)
    reports = Reports(np.full(live.size, s.tick, dtype=np.int64), live, s.x[live], s.y[live], burning_seen[live])
    if map_reports is not None:
        arrived = map_reports(s, reports)
        if arrived is not reports:  # some lost or late: the deposits of what reaches the map now
            fire_cells, _, cov_cells, _ = report_deposits(arrived, n, cr)

    # 5. fields (Eq. 4)
    reflect = pcfg.boundary == "reflecting"
    s.rho_fire = diffuse_evaporate(s.rho_fire, (fire_cells, pcfg.fire_deposit), pcfg.mu_fire, pcfg.evap_fire,
                                   pcfg.cap, reflect)
    s.rho_cov = diffuse_evaporate(s.rho_cov, (cov_cells, pcfg.cov_deposit), pcfg.mu_cov, pcfg.evap_cov, pcfg.cap,
                                  reflect)

    # 6. reward
    rc = cfg.reward
    cr = rc.collision_radius
    near = drones_in_windows(s, inner(flat, cr), inner(valid, cr)).any(axis=(1, 2))
    m = rc.edge_margin
    edge = off_grid | (s.x < m) | (s.y < m) | (s.x >= n - m) | (s.y >= n - m)
    charged = team_charge(rc, ignited, s.x, s.y, s.alive, n) if rc.kind == "team" else None
    reward_inputs = {"newly_seen": newly_in_window, "already_seen": already_in_window,
                     "fire_contact": detected | can_drop, "near_drone": near, "edge": edge, "put_out": put_out_by,
                     "charged": charged}
    s.reward = reward_fn(rc, **reward_inputs) * s.alive

    # 7. modes, refuel, cooldown
    serviced = update_modes(cfg, s.x, s.y, s.payload, s.battery, s.mode, s.alive)
    active = s.alive & (s.mode != MODE_RETURN) & (s.mode != MODE_HOLD)  # return and hold last until they end
    s.mode[active] = np.where(detected[active], MODE_SUPPRESS, MODE_SEARCH)
    np.maximum(s.cooldown - 1, 0, out=s.cooldown)
    events = StepEvents(
        tick=s.tick, ignited=int(ignited.size), extinguished=int(put_out.size), drops=int(can_drop.sum()),
        burning=burning_after, newly_seen=newly_seen,
        dropped=can_drop, put_out_by=put_out_by, detected=detected, blocked=blocked, off_grid=off_grid,
        serviced=serviced, fire_deposits=fire_cells, reports=reports, reward_inputs=reward_inputs)
    s.tick += 1
    return s, events
