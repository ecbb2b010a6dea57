"""Drone bodies: occupancy (resolve_moves), return to base and refuelling, drops and cooldown."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.factory import make_policy
from core.actions import MODE_RETURN, MODE_SEARCH, MOVE_DX, MOVE_DY, STAY, Actions
from core.config import Config
from world import fire
from world.drones import in_base, resolve_moves, toward
from world.episode import run_episode
from world.sensing import observe
from world.state import base_cells, init_state
from world.step import step

E, NE, N_, NW, W, SW, S, SE = range(8)


def _resolve(xy, moves, n=10, alive=None):
    xy = np.asarray(xy, dtype=np.int64)
    alive = np.ones(len(xy), dtype=bool) if alive is None else np.asarray(alive)
    nx, ny, off, blocked = resolve_moves(xy[:, 0].copy(), xy[:, 1].copy(), np.asarray(moves, dtype=np.int64),
                                         alive, n)
    return np.stack([nx, ny], axis=1).tolist(), off.tolist(), blocked.tolist()


def test_move_ids_point_45k_degrees_counter_clockwise_from_east():
    for k in range(8):
        ang = np.deg2rad(45 * k)
        assert (MOVE_DX[k], MOVE_DY[k]) == (round(np.cos(ang)), round(np.sin(ang)))
    assert (MOVE_DX[STAY], MOVE_DY[STAY]) == (0, 0)


def test_two_claims_on_one_cell_lowest_index_wins():
    # drone 0 comes from the east, drone 1 from the west; both want (3, 2)
    xy, off, blocked = _resolve([[4, 2], [2, 2]], [W, E])
    assert xy == [[3, 2], [2, 2]] and blocked == [False, True] and off == [False, False]
    # the same geometry, indices swapped: the winner follows the index, not the direction
    xy, off, blocked = _resolve([[2, 2], [4, 2]], [E, W])
    assert xy == [[3, 2], [4, 2]] and blocked == [False, True]
    # three claims (diagonals included): only drone 0 gets in
    xy, _, blocked = _resolve([[5, 5], [3, 3], [3, 5]], [SW, NE, SE])
    assert xy == [[4, 4], [3, 3], [3, 5]] and blocked == [False, True, True]


def test_a_stayer_keeps_its_cell_against_a_lower_index():
    xy, _, blocked = _resolve([[2, 2], [3, 2]], [E, STAY])
    assert xy == [[2, 2], [3, 2]] and blocked == [True, False]


def test_chain_of_blocked_moves_propagates():
    # 0 -> 1's cell, 1 -> 2's cell, 2 stays: 1 is blocked, so 0 is blocked too
    xy, _, blocked = _resolve([[1, 1], [2, 1], [3, 1]], [E, E, STAY])
    assert xy == [[1, 1], [2, 1], [3, 1]] and blocked == [True, True, False]
    # 3 -> 2's cell, 2 -> 1's cell, 1 -> 0's cell, 0 blocked at the grid edge (off-grid move)
    xy, off, blocked = _resolve([[0, 4], [1, 4], [2, 4], [3, 4]], [W, W, W, W])
    assert xy == [[0, 4], [1, 4], [2, 4], [3, 4]]
    assert off == [True, False, False, False] and blocked == [False, True, True, True]
    # a free head lets the whole train move
    xy, _, blocked = _resolve([[1, 1], [2, 1], [3, 1]], [E, E, E])
    assert xy == [[2, 1], [3, 1], [4, 1]] and blocked == [False, False, False]


def test_chain_blocked_through_a_conflict_loser():
    # 2 loses the fight for (5, 5) to 1, so 3, which wanted 2's cell, must stay as well
    xy, _, blocked = _resolve([[0, 0], [4, 5], [6, 5], [7, 5]], [STAY, E, W, W])
    assert xy == [[0, 0], [5, 5], [6, 5], [7, 5]] and blocked == [False, False, True, True]


def test_swaps_and_rotations_are_allowed():
    xy, _, blocked = _resolve([[1, 1], [2, 1]], [E, W])
    assert xy == [[2, 1], [1, 1]] and blocked == [False, False]
    # a 2x2 rotation
    xy, _, blocked = _resolve([[1, 1], [2, 1], [2, 2], [1, 2]], [E, N_, W, S])
    assert xy == [[2, 1], [2, 2], [1, 2], [1, 1]] and not any(blocked)


@pytest.mark.parametrize("pos,move", [([0, 0], SW), ([0, 5], W), ([5, 0], S), ([9, 9], NE), ([9, 3], E),
                                      ([4, 9], N_), ([9, 0], SE), ([0, 9], NW)])
def test_moves_off_the_grid_are_refused(pos, move):
    xy, off, blocked = _resolve([pos], [move], n=10)
    assert xy == [pos] and off == [True] and blocked == [False]


def test_lost_drones_hold_no_cell_and_do_not_move():
    xy, _, blocked = _resolve([[3, 2], [2, 2]], [E, E], alive=[False, True])
    assert xy == [[3, 2], [3, 2]] and blocked == [False, False]


@settings(max_examples=80, deadline=None)
@given(data=st.data(), n=st.integers(3, 8), count=st.integers(1, 20))
def test_resolve_moves_invariants(data, n, count):
    count = min(count, n * n)
    cells = data.draw(st.lists(st.integers(0, n * n - 1), min_size=count, max_size=count, unique=True))
    moves = np.array(data.draw(st.lists(st.integers(0, 8), min_size=count, max_size=count)), dtype=np.int64)
    x, y = np.array(cells) % n, np.array(cells) // n
    x, y = x.astype(np.int64), y.astype(np.int64)
    nx, ny, off, blocked = resolve_moves(x.copy(), y.copy(), moves, np.ones(count, dtype=bool), n)
    final = set(zip(nx.tolist(), ny.tolist(), strict=True))
    assert len(final) == count  # never two drones in one cell
    assert np.all((nx >= 0) & (nx < n) & (ny >= 0) & (ny < n))
    tx, ty = x + MOVE_DX[moves], y + MOVE_DY[moves]
    np.testing.assert_array_equal(off, (tx < 0) | (tx >= n) | (ty < 0) | (ty >= n))
    assert not np.any(off & blocked)
    ok = ~off & ~blocked
    np.testing.assert_array_equal(nx[ok], tx[ok])
    np.testing.assert_array_equal(ny[ok], ty[ok])
    np.testing.assert_array_equal(nx[~ok], x[~ok])
    np.testing.assert_array_equal(ny[~ok], y[~ok])
    # a drone is only refused when its target really ends up occupied
    for i in np.flatnonzero(blocked):
        assert (int(tx[i]), int(ty[i])) in final
        assert moves[i] != STAY


def _occupancy_cfg(count: int) -> Config:
    return Config().replace(
        world={"grid": 80, "ticks": 120, "ignitions": 3, "ignition_min_base_distance": 20},
        drones={"count": count, "base_radius": 5.0})


@pytest.mark.parametrize("algo,count", [("heuristic", 40), ("levy", 30), ("levy", 50)])
def test_occupancy_never_violated_over_an_episode(algo, count):
    cfg = _occupancy_cfg(count)
    policy = make_policy(algo, cfg)
    stats = {"ticks": 0, "blocked": 0, "moved": 0}
    prev = {}

    def on_tick(state, events):
        live = state.alive
        keys = state.y[live] * state.grid + state.x[live]
        assert np.unique(keys).size == keys.size, f"tick {events.tick}: two drones share a cell"
        assert np.all((state.x >= 0) & (state.x < state.grid) & (state.y >= 0) & (state.y < state.grid))
        if prev:
            step_len = np.maximum(np.abs(state.x - prev["x"]), np.abs(state.y - prev["y"]))
            assert step_len.max() <= 1  # one Moore step at most
            stats["moved"] += int(np.count_nonzero(step_len))
        prev["x"], prev["y"] = state.x.copy(), state.y.copy()
        stats["blocked"] += int(events.blocked.sum())
        stats["ticks"] += 1

    run_episode(cfg, policy, seed=11, on_tick=on_tick)
    assert stats["ticks"] == cfg.world.ticks
    assert stats["moved"] > count * 20  # the swarm did fly around
    assert stats["blocked"] > 0  # and the constraint was actually exercised


def test_base_cells_are_inside_the_base_nearest_first():
    cfg = Config().replace(world={"grid": 40}, drones={"base_x": 1, "base_y": 2, "base_radius": 3.0})
    bx, by = base_cells(cfg)
    assert np.all(in_base(cfg, bx, by)) and np.all(bx >= 0) and np.all(by >= 0)
    d2 = (bx - 1) ** 2 + (by - 2) ** 2
    assert np.all(np.diff(d2) >= 0)
    assert (bx[0], by[0]) == (1, 2)
    assert np.unique(by * 40 + bx).size == bx.size
    # every in-grid cell of the disc is listed
    yy, xx = np.mgrid[0:40, 0:40]
    assert bx.size == np.count_nonzero((xx - 1) ** 2 + (yy - 2) ** 2 <= 9)


def test_toward_moves_one_step_closer():
    rng = np.random.default_rng(0)
    x, y = rng.integers(0, 50, 200), rng.integers(0, 50, 200)
    m = toward(x, y, 8, 8)
    nx, ny = x + MOVE_DX[m], y + MOVE_DY[m]
    before = np.maximum(np.abs(x - 8), np.abs(y - 8))
    after = np.maximum(np.abs(nx - 8), np.abs(ny - 8))
    assert np.all(after == np.maximum(before - 1, 0))
    assert np.all(m[(x == 8) & (y == 8)] == STAY)


def _quiet_cfg(**drones) -> Config:
    """No fire at all, so only battery and payload drive the modes."""
    return Config().replace(world={"grid": 60, "ticks": 200, "ignitions": 0}, drones={"count": 4, **drones})


def test_low_battery_returns_to_base_and_refuels_in_an_episode():
    cfg = _quiet_cfg(move_cost=0.02, hover_cost=0.0)
    policy = make_policy("heuristic", cfg)
    log = {"return_ticks": [], "serviced": [], "max_dist": 0.0, "min_batt": 1.0}
    dist_prev = {}

    def on_tick(state, events):
        d = np.hypot(state.x - cfg.drones.base_x, state.y - cfg.drones.base_y)
        log["max_dist"] = max(log["max_dist"], float(d.max()))
        log["min_batt"] = min(log["min_batt"], float(state.battery.min()))
        ret = state.mode == MODE_RETURN
        if ret.any():
            log["return_ticks"].append(events.tick)
            assert np.all(state.battery[ret] < cfg.drones.return_battery)
        for i in np.flatnonzero(events.serviced):
            log["serviced"].append((events.tick, i))
            assert state.battery[i] == 1.0 and state.payload[i] == cfg.drones.payload
            assert state.mode[i] == MODE_SEARCH
            assert in_base(cfg, state.x[i:i + 1], state.y[i:i + 1])[0]
        # a returning drone never gets farther from the base (Chebyshev) than the tick before
        cheb = np.maximum(np.abs(state.x - cfg.drones.base_x), np.abs(state.y - cfg.drones.base_y))
        if "c" in dist_prev:
            was_ret = dist_prev["ret"]
            assert np.all(cheb[was_ret] <= dist_prev["c"][was_ret])
        dist_prev["c"], dist_prev["ret"] = cheb, ret.copy()

    ep = run_episode(cfg, policy, seed=2, on_tick=on_tick)
    assert log["max_dist"] > cfg.drones.base_radius + 5  # drones left the base
    assert log["return_ticks"], "no drone ever entered RETURN"
    assert log["return_ticks"][0] >= 24  # 0.5 / 0.02 = 25 moves at the earliest
    assert len({i for _, i in log["serviced"]}) == cfg.drones.count  # every drone got home and was serviced
    assert log["min_batt"] > 0
    assert ep.final.battery.min() > 0


def _far_drone_state(cfg: Config):
    s = init_state(cfg, 0)
    s.x[0], s.y[0] = 40, 30  # far from the base at (8, 8), on a free cell
    return s


def test_low_battery_sends_a_drone_home_directly():
    cfg = _quiet_cfg(hover_cost=0.0, move_cost=0.0)
    s = _far_drone_state(cfg)
    s.battery[0] = 0.4
    s, ev = step(s, Actions.stay(cfg.drones.count), 0)
    assert s.mode[0] == MODE_RETURN and not ev.serviced[0]
    assert np.all(s.mode[1:] == MODE_SEARCH)
    for _ in range(60):
        # the policy asks to fly away (east); a returning drone ignores it
        s, ev = step(s, Actions(np.full(cfg.drones.count, E), np.zeros(cfg.drones.count, dtype=bool)), 0)
        if ev.serviced[0]:
            break
    assert ev.serviced[0]
    assert in_base(cfg, s.x[:1], s.y[:1])[0]
    assert s.battery[0] == 1.0 and s.mode[0] == MODE_SEARCH


@pytest.mark.parametrize("when_empty", [True, False])
def test_empty_payload_returns_only_with_return_when_empty(when_empty):
    cfg = _quiet_cfg(return_when_empty=when_empty, payload=7)
    s = _far_drone_state(cfg)
    s.payload[0] = 0
    stay = Actions.stay(cfg.drones.count)
    serviced = False
    for _ in range(60):
        s, ev = step(s, stay, 0)
        serviced |= bool(ev.serviced[0])
        if serviced:
            break
    if when_empty:
        assert serviced and s.payload[0] == 7 and in_base(cfg, s.x[:1], s.y[:1])[0]
    else:
        assert not serviced and s.payload[0] == 0 and (s.x[0], s.y[0]) == (40, 30)
        assert s.mode[0] != MODE_RETURN


def test_payload_exhausted_by_drops_triggers_return_in_an_episode():
    # fire right next to the base, a payload of two balls: drones drop, run dry, fly home, reload
    cfg = Config().replace(
        world={"grid": 60, "ticks": 150, "ignitions": [[16, 16], [17, 16], [16, 17], [18, 18], [20, 16]]},
        vegetation={"kind": "forest", "density": 1.0},
        fire={"temperature_c": 35.0, "humidity_pct": 20.0},
        drones={"count": 6, "payload": 2, "cooldown_ticks": 1})
    policy = make_policy("heuristic", cfg)
    log = {"drops": 0, "empty_return": 0, "reloads": 0}

    def on_tick(state, events):
        log["drops"] += events.drops
        log["empty_return"] += int(np.count_nonzero((state.mode == MODE_RETURN) & (state.payload == 0)
                                                    & (state.battery >= cfg.drones.return_battery)))
        log["reloads"] += int(np.count_nonzero(events.serviced & (state.payload == 2)))

    run_episode(cfg, policy, seed=0, on_tick=on_tick)
    assert log["drops"] > 2
    assert log["empty_return"] > 0
    assert log["reloads"] > 0


# ---- drops --------------------------------------------------------------------------------------------

def _drop_cfg(**drones) -> Config:
    return Config().replace(
        world={"grid": 40, "ticks": 50, "ignitions": 0},
        vegetation={"kind": "forest", "density": 1.0},
        fire={"temperature_c": 0.0, "humidity_pct": 100.0, "wind_speed_ms": 0.0},  # R0 < 0: no spread
        drones={"count": 2, **drones})


def _ignite(s, cells):
    for x, y in cells:
        s.cells[y, x] = fire.BURNING
        s.fuel_left[y, x] = 40


def test_drop_extinguishes_the_suppression_window_only():
    cfg = _drop_cfg(suppress_radius=2)
    s = init_state(cfg, 0)
    s.x[0], s.y[0] = 20, 20
    inside = [(22, 20), (18, 18), (20, 22), (21, 19)]
    outside = [(23, 20), (20, 17), (17, 23)]
    _ignite(s, inside + outside)
    s, ev = step(s, Actions(np.array([STAY, STAY]), np.array([True, False])), 0)
    assert ev.drops == 1 and ev.dropped.tolist() == [True, False]
    assert ev.extinguished == len(inside)
    for x, y in inside:
        assert s.cells[y, x] == fire.BURNED and s.fuel_left[y, x] == 0
    for x, y in outside:
        assert s.cells[y, x] == fire.BURNING
    assert s.payload.tolist() == [cfg.drones.payload - 1, cfg.drones.payload]
    assert s.cooldown[0] == cfg.drones.cooldown_ticks - 1  # set by the drop, then one tick elapsed


def test_drop_without_fire_in_range_keeps_the_payload():
    cfg = _drop_cfg(suppress_radius=2)
    s = init_state(cfg, 0)
    s.x[0], s.y[0] = 20, 20
    _ignite(s, [(23, 23), (20, 25)])  # fire in sight (detect radius 3) but out of suppression range
    s, ev = step(s, Actions(np.array([STAY, STAY]), np.array([True, True])), 0)
    assert ev.drops == 0 and ev.extinguished == 0 and not ev.dropped.any()
    assert s.payload.tolist() == [cfg.drones.payload] * 2 and s.cooldown.tolist() == [0, 0]
    assert ev.detected[0]  # the fire at (23, 23) is inside the 7x7 sensing window


def test_drop_needs_payload():
    cfg = _drop_cfg()
    s = init_state(cfg, 0)
    s.x[0], s.y[0] = 20, 20
    s.payload[0] = 0
    _ignite(s, [(21, 20)])
    s, ev = step(s, Actions(np.array([STAY, STAY]), np.array([True, False])), 0)
    assert ev.drops == 0 and s.cells[20, 21] == fire.BURNING


@pytest.mark.parametrize("cooldown", [0, 1, 3, 5])
def test_cooldown_spaces_drops_by_cooldown_ticks(cooldown):
    cfg = _drop_cfg(cooldown_ticks=cooldown, payload=40)
    s = init_state(cfg, 0)
    s.x[0], s.y[0] = 20, 20
    drop_ticks = []
    for t in range(16):
        _ignite(s, [(21, 21)])  # fire in range every tick
        s, ev = step(s, Actions(np.array([STAY, STAY]), np.array([True, False])), 0)
        if ev.dropped[0]:
            drop_ticks.append(t)
            assert s.cells[21, 21] == fire.BURNED
        else:
            assert s.cells[21, 21] == fire.BURNING
    gap = max(cooldown, 1)
    assert drop_ticks == list(range(0, 16, gap))
    assert s.payload[0] == 40 - len(drop_ticks)


def test_observed_cooldown_agrees_with_the_drop_rule():
    cfg = _drop_cfg(cooldown_ticks=4)
    s = init_state(cfg, 0)
    s.x[0], s.y[0] = 20, 20
    for t in range(10):
        _ignite(s, [(19, 20)])
        obs = observe(s)
        s, ev = step(s, Actions(np.array([STAY, STAY]), np.array([True, False])), 0)
        assert ev.dropped[0] == (obs.cooldown[0] == 0), t
