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

:func:`step_worlds` runs the tick on a stack of B worlds (world.worlds) at once, each with its own seed;
:func:`step` is that on one world.  A world's result does not depend on the others of its stack: its
cells, draws, deposits and drone claims are its own, and every sum over several of its cells is taken in
the order it has alone.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from comms.reports import Reports, report_deposits
from core.actions import MODE_HOLD, MODE_RETURN, MODE_SEARCH, MODE_SUPPRESS, STAY, Actions, policy_moves
from core.pheromone import compiled_kernels, diffuse_evaporate_fields
from core.windows import gather, inner, world_window_index

from . import fire
from .drones import resolve_moves, toward, update_modes
from .reward import reward as reward_fn
from .reward import team_charge
from .sensing import SENSE_RADIUS, detect_mask, drones_in_windows, occupancy
from .state import WorldState
from .worlds import Worlds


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


MapReports = Callable[[WorldState, Reports], Reports]  # the link's up hook (comms.maps.MapLink.uplink)


def step(state: WorldState, actions: Actions, seed: int, inplace: bool = False,
         map_reports: MapReports | None = None) -> tuple[WorldState, StepEvents]:
    """One tick.  ``map_reports`` (the link, comms.maps) turns this tick's map reports into those that
    reach the world's map now (some lost, some late ones from earlier ticks); None = a perfect link."""
    s = state if inplace else state.copy()
    (events,) = step_worlds(Worlds.view(s), actions, [seed], [map_reports])
    return s, events


def step_worlds(w: Worlds, actions: Actions, seeds: Sequence[int],
                map_reports: Sequence[MapReports | None] | None = None) -> list[StepEvents]:
    """One tick of every world of the stack, in place: ``actions`` of its B * D drones (world by world),
    ``seeds[b]`` world b's episode seed, ``map_reports[b]`` its link (None: perfect).  Returns each world's
    events; their per-drone arrays are views of this tick's arrays of the whole stack."""
    cfg = w.cfg
    dcfg, pcfg = cfg.drones, cfg.pheromone
    n, nd, nb = w.grid, w.n_drones, w.size
    nn = n * n
    if len(seeds) != nb:
        raise ValueError(f"{nb} worlds need {nb} seeds, got {len(seeds)}")
    offset = w.cell_offset()
    cells_flat = w.cells.reshape(-1)
    x, y, alive = w.x.reshape(-1), w.y.reshape(-1), w.alive.reshape(-1)
    payload, battery, cooldown, mode = (w.payload.reshape(-1), w.battery.reshape(-1), w.cooldown.reshape(-1),
                                        w.mode.reshape(-1))
    ticks = w.ticks()

    # 1. drops (windows only for the drones that may drop: most ticks none asks); a holding drone drops nothing
    holding = mode == MODE_HOLD
    can_drop = actions.drop & alive & (payload > 0) & (cooldown == 0) & ~holding
    put_out = np.zeros(0, dtype=np.int64)
    put_out_by = np.zeros(nb * nd, dtype=np.int64)  # burning cells in each dropping drone's window
    if can_drop.any():
        who = np.flatnonzero(can_drop)
        sflat, svalid = world_window_index(x[who], y[who], dcfg.suppress_radius, n,
                                           None if offset is None else offset[who])
        burning_near = (cells_flat[sflat] == fire.BURNING) & svalid
        in_range = burning_near.any(axis=(1, 2))
        can_drop[who[~in_range]] = False
        put_out_by[who] = burning_near.sum(axis=(1, 2))
        put_out = np.unique(sflat[in_range][burning_near[in_range]])
        cells_flat[put_out] = fire.BURNED
        w.fuel_left.reshape(-1)[put_out] = 0
        payload[can_drop] -= 1
        cooldown[can_drop] = dcfg.cooldown_ticks

    # 2. moves
    returning = mode == MODE_RETURN
    move = actions.move
    if returning.any():
        move = np.where(returning, toward(x, y, dcfg.base_x, dcfg.base_y), move)
    if holding.any():
        move = np.where(holding, STAY, move)
    nx, ny, off_grid, blocked = resolve_moves(x, y, move, alive, n, offset)
    moved = (nx != x) | (ny != y)
    battery -= np.where(moved, dcfg.move_cost, dcfg.hover_cost) * alive
    x[...], y[...] = nx, ny

    # 3. fire
    ignited, burning_after = fire.fire_steps(w.cells, w.fuel_left, w.spread_prob, w.burn_ticks, seeds, ticks)
    ignited_by = _per_world(ignited, nn, nb)
    for b, s in enumerate(w.states):
        s.ignited_total += int(ignited_by[b])

    # 4. sensing and deposits (lost drones sense nothing); the reward's near-drone test reads the same windows
    sense = _sense_reference if compiled_kernels() is None else _sense_compiled
    newly_in_window, already_in_window, newly_seen, burning_seen, detected, near, fire_cells, cov_cells = sense(
        w, x, y, alive, offset)
    cr = pcfg.cov_deposit_radius
    reports = []
    for b, s in enumerate(w.states):
        rows = slice(b * nd, (b + 1) * nd)
        live = np.flatnonzero(alive[rows])
        mine = Reports(np.full(live.size, s.tick, dtype=np.int64), live, x[rows][live], y[rows][live],
                       burning_seen[rows][live])
        hook = None if map_reports is None else map_reports[b]
        if hook is not None:
            arrived = hook(s, mine)
            if arrived is not mine:  # some lost or late: the deposits of what reaches the map now
                fire_cells[b], _, cov_cells[b], _ = report_deposits(arrived, n, cr)
        reports.append(mine)

    # 5. fields (Eq. 4)
    reflect = pcfg.boundary == "reflecting"
    known = w.field_boxes()
    boxes = [None, None] if known is None else list(known)
    for i, (rho, cells, amount, mu, evap) in enumerate((
            (w.rho_fire, fire_cells, pcfg.fire_deposit, pcfg.mu_fire, pcfg.evap_fire),
            (w.rho_cov, cov_cells, pcfg.cov_deposit, pcfg.mu_cov, pcfg.evap_cov))):
        starts = np.cumsum([0] + [c.size for c in cells])
        boxes[i] = diffuse_evaporate_fields(rho, np.concatenate(cells), starts, amount, mu, evap, pcfg.cap, reflect,
                                            boxes[i])
    w.keep_field_boxes(np.stack(boxes))

    # 6. reward
    rc = cfg.reward
    m = rc.edge_margin
    edge = off_grid | (x < m) | (y < m) | (x >= n - m) | (y >= n - m)
    charged = None
    if rc.kind == "team":
        starts = np.searchsorted(ignited, np.arange(nb + 1) * nn)
        charged = np.concatenate([team_charge(rc, ignited[starts[b]:starts[b + 1]] - b * nn, x[b * nd:(b + 1) * nd],
                                              y[b * nd:(b + 1) * nd], alive[b * nd:(b + 1) * nd], n)
                                  for b in range(nb)])
    reward_inputs = {"newly_seen": newly_in_window, "already_seen": already_in_window,
                     "fire_contact": detected | can_drop, "near_drone": near, "edge": edge, "put_out": put_out_by,
                     "charged": charged}
    w.reward.reshape(-1)[...] = reward_fn(rc, **reward_inputs) * alive

    # 7. modes, refuel, cooldown
    serviced = update_modes(cfg, x, y, payload, battery, mode, alive)
    active = alive & policy_moves(mode)  # return and hold last until they end
    mode[active] = np.where(detected[active], MODE_SUPPRESS, MODE_SEARCH)
    np.maximum(cooldown - 1, 0, out=cooldown)
    extinguished = _per_world(put_out, nn, nb)
    drops = can_drop.reshape(nb, nd).sum(axis=1)
    events = []
    for b, s in enumerate(w.states):
        rows = slice(b * nd, (b + 1) * nd)
        events.append(StepEvents(
            tick=s.tick, ignited=int(ignited_by[b]), extinguished=int(extinguished[b]), drops=int(drops[b]),
            burning=int(burning_after[b]), newly_seen=int(newly_seen[b]),
            dropped=can_drop[rows], put_out_by=put_out_by[rows], detected=detected[rows], blocked=blocked[rows],
            off_grid=off_grid[rows], serviced=serviced[rows], fire_deposits=fire_cells[b], reports=reports[b],
            reward_inputs={k: None if v is None else v[rows] for k, v in reward_inputs.items()}))
        s.tick += 1
    return events


Sensed = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[np.ndarray],
               list[np.ndarray]]


def _sense_reference(w: Worlds, x: np.ndarray, y: np.ndarray, alive: np.ndarray,
                     offset: np.ndarray | None) -> Sensed:
    """Stage 4 after the moves, marking the cells seen in place: per drone the cells its footprint reveals inside
    the reward window and those seen before there, per world the cells seen for the first time, the burning
    cells each drone detects (M, 7, 7) and whether it detects any, whether another live drone is within the
    collision radius, and each world's fire and coverage deposits in the order it has alone (drone by drone):
    flat cells inside its own grid.  The numpy reference of world.sensing_kernel.sense_windows."""
    cfg = w.cfg
    dcfg, n, nd, nb = cfg.drones, w.grid, w.n_drones, w.size
    nn = n * n
    # One window wide enough for the detection window, the seen footprint and the reward window; the narrower
    # ones are its centred parts.
    fr, rr = dcfg.seen_radius, cfg.reward.window_radius
    wide, wide_valid = world_window_index(x, y, max(SENSE_RADIUS, fr, rr), n, offset)
    wide_valid = wide_valid & alive[:, None, None]
    flat, valid = inner(wide, SENSE_RADIUS), inner(wide_valid, SENSE_RADIUS)
    seen_before = gather(w.seen, wide, wide_valid, True)
    fresh = ~seen_before & wide_valid
    newly_in_window = inner(fresh, min(fr, rr)).sum(axis=(1, 2))  # what the footprint reveals, in the window
    already_in_window = inner(seen_before & wide_valid, rr).sum(axis=(1, 2))
    seen_flat = w.seen.reshape(-1)
    fresh_cells = np.sort(inner(wide, fr)[inner(fresh, fr)])  # overlapping footprints repeat cells
    seen_flat[fresh_cells] = True
    first_seen = fresh_cells[np.concatenate([[True], fresh_cells[1:] != fresh_cells[:-1]])] if fresh_cells.size \
        else fresh_cells
    burning_seen = (w.cells.reshape(-1)[flat] == fire.BURNING) & valid & detect_mask(dcfg.detect_radius)
    cr, near_r = cfg.pheromone.cov_deposit_radius, cfg.reward.collision_radius
    cov_valid = inner(valid, cr)
    near = drones_in_windows(w, inner(flat, near_r), inner(valid, near_r)).any(axis=(1, 2))
    return (newly_in_window, already_in_window, _per_world(first_seen, nn, nb), burning_seen,
            burning_seen.any(axis=(1, 2)), near, _split(flat[burning_seen], burning_seen, nn, nb, nd),
            _split(inner(flat, cr)[cov_valid], cov_valid, nn, nb, nd))


def _sense_compiled(w: Worlds, x: np.ndarray, y: np.ndarray, alive: np.ndarray,
                    offset: np.ndarray | None) -> Sensed:
    """:func:`_sense_reference` in one pass per drone (world.sensing_kernel.sense_windows), the same arrays."""
    from . import sensing_kernel

    cfg = w.cfg
    newly, already, first_seen, burning, detected, near, fire_cells, fire_count, cov_cells, cov_count = \
        sensing_kernel.sense_windows(
            w.seen.reshape(-1), w.cells.reshape(-1), occupancy(w), x, y, alive,
            np.zeros(x.size, dtype=np.int64) if offset is None else offset, w.grid, w.size, SENSE_RADIUS,
            cfg.drones.seen_radius, cfg.reward.window_radius, cfg.drones.detect_radius,
            cfg.pheromone.cov_deposit_radius, cfg.reward.collision_radius)
    return (newly, already, first_seen, burning, detected, near, np.split(fire_cells, np.cumsum(fire_count)[:-1]),
            np.split(cov_cells, np.cumsum(cov_count)[:-1]))


def _per_world(cells: np.ndarray, nn: int, nb: int) -> np.ndarray:
    """(B,) how many of the flat stack ``cells`` lie in each world."""
    return np.array([cells.size]) if nb == 1 else np.bincount(cells // nn, minlength=nb)


def _split(cells: np.ndarray, mask: np.ndarray, nn: int, nb: int, nd: int) -> list[np.ndarray]:
    """``cells`` (= some array[mask], mask (B * D, ...) world by world) cut into each world's part, as flat
    cells of its own grid."""
    if nb == 1:
        return [cells]
    ends = np.cumsum(mask.reshape(nb, -1).sum(axis=1))
    parts = np.split(cells, ends[:-1])
    return [p - b * nn for b, p in enumerate(parts)]
