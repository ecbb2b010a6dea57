"""Fire spread of the world core: wind, slope, humidity, bare ground, burn-out (world/fire.py)."""

from __future__ import annotations

import numpy as np
import pytest

from core.actions import MOVE_DX, MOVE_DY, Actions
from core.config import VEGETATION_TYPES, Config
from world import fire
from world.state import init_state
from world.step import step

N = 61
C = N // 2  # the ignition cell (C, C) is the centre of the grid
SEEDS = range(5)
TICKS = 60


def _fire_cfg(**fire_keys) -> Config:
    """A uniform forest, one ignition in the middle, no drones, a hot dry day (fire spreads fast)."""
    base = Config().replace(
        world={"grid": N, "ticks": TICKS, "ignitions": [[C, C]]}, drones={"count": 0},
        vegetation={"kind": "forest", "density": 1.0},
        fire={"temperature_c": 35.0, "humidity_pct": 20.0})
    return base.replace(fire=fire_keys) if fire_keys else base


def _burn(cfg: Config, seed: int, ticks: int):
    state = init_state(cfg, seed)
    actions = Actions.stay(0)
    for _ in range(ticks):
        state, _ = step(state, actions, seed, inplace=True)
    return state


def _touched(state) -> tuple[np.ndarray, np.ndarray]:
    """(ys, xs) of every cell that burns or has burned."""
    return np.nonzero(state.cells >= fire.BURNING)


def test_wind_from_west_spreads_fire_farther_east_than_west():
    east, west, reach_e, reach_w = [], [], [], []
    for seed in SEEDS:
        ys, xs = _touched(_burn(_fire_cfg(wind_speed_ms=8.0, wind_from_deg=270.0), seed, TICKS))
        east.append(np.count_nonzero(xs > C))
        west.append(np.count_nonzero(xs < C))
        reach_e.append(xs.max() - C)
        reach_w.append(C - xs.min())
    assert np.mean(east) > 3 * np.mean(west), (east, west)
    assert np.mean(reach_e) > 2 * np.mean(reach_w), (reach_e, reach_w)


def test_reversed_wind_reverses_the_asymmetry():
    east, west = [], []
    for seed in SEEDS:
        ys, xs = _touched(_burn(_fire_cfg(wind_speed_ms=8.0, wind_from_deg=90.0), seed, TICKS))
        east.append(np.count_nonzero(xs > C))
        west.append(np.count_nonzero(xs < C))
    assert np.mean(west) > 3 * np.mean(east), (east, west)


def test_fire_runs_uphill_faster_than_downhill():
    cfg = _fire_cfg().replace(terrain={"kind": "incline", "slope_deg": 15.0, "uphill_toward_deg": 0.0})
    state0 = init_state(cfg, 0)
    # the incline rises toward the north: elevation grows with y and is constant along x
    elev = state0.static.elevation
    assert np.all(np.diff(elev, axis=0) > 0)
    np.testing.assert_allclose(np.diff(elev, axis=1), 0, atol=1e-3)
    north, south = [], []
    for seed in SEEDS:
        ys, xs = _touched(_burn(cfg, seed, TICKS))
        north.append(np.count_nonzero(ys > C))
        south.append(np.count_nonzero(ys < C))
    assert np.mean(north) > 1.5 * np.mean(south), (north, south)


def test_spread_table_wind_and_slope_directions():
    # direction d of the table is the direction the fire travels; east = 0, north = 2, west = 4, south = 6
    cfg = _fire_cfg(wind_speed_ms=8.0, wind_from_deg=270.0)
    veg = np.zeros((N, N), dtype=np.int8)  # grass everywhere
    flat = np.zeros((N, N), dtype=np.float32)
    p = fire.spread_table(cfg, flat, veg)
    assert p.shape == (8, N, N) and p.dtype == np.float32
    inner = (slice(2, -2), slice(2, -2))
    assert np.all(p[0][inner] > p[2][inner]) and np.all(p[2][inner] > p[4][inner])
    np.testing.assert_allclose(p[2][inner], p[6][inner])  # crosswind north == crosswind south
    # no wind: the four straight directions are equal, diagonals (distance sqrt 2) are less likely
    calm = fire.spread_table(_fire_cfg(wind_speed_ms=0.0), flat, veg)
    np.testing.assert_allclose(calm[0][inner], calm[4][inner])
    np.testing.assert_allclose(calm[2][inner], calm[6][inner])
    np.testing.assert_allclose(calm[0][inner], calm[2][inner])
    assert np.all(calm[1][inner] < calm[0][inner])
    # an incline rising north: fire travelling north (uphill) beats fire travelling south
    cfg_inc = cfg.replace(fire={"wind_speed_ms": 0.0},
                          terrain={"kind": "incline", "slope_deg": 20.0, "uphill_toward_deg": 0.0})
    yy = np.mgrid[0:N, 0:N][0].astype(np.float32)
    slope = yy * cfg_inc.terrain.cell_size_m * np.tan(np.deg2rad(20.0))
    q = fire.spread_table(cfg_inc, slope.astype(np.float32), veg)
    assert np.all(q[2][inner] > calm[2][inner]) and np.all(q[6][inner] < calm[6][inner])


def test_spread_table_has_no_sources_outside_the_grid_and_no_bare_targets():
    cfg = _fire_cfg(wind_speed_ms=5.0)
    rng = np.random.default_rng(1)
    veg = rng.integers(-1, 3, size=(N, N)).astype(np.int8)
    p = fire.spread_table(cfg, np.zeros((N, N), dtype=np.float32), veg)
    for d in range(8):
        dx, dy = int(MOVE_DX[d]), int(MOVE_DY[d])
        # prob[d, y, x] is ignition of (x, y) from (x - dx, y - dy); a source off the grid gives 0
        if dx > 0:
            assert np.all(p[d][:, 0] == 0)
        if dx < 0:
            assert np.all(p[d][:, -1] == 0)
        if dy > 0:
            assert np.all(p[d][0, :] == 0)
        if dy < 0:
            assert np.all(p[d][-1, :] == 0)
        assert np.all(p[d][veg < 0] == 0)
        assert np.all(p[d] <= cfg.fire.max_spread_prob)
    assert np.all(p[0][2:-2, 2:-2][veg[2:-2, 2:-2] >= 0] > 0)


def test_higher_humidity_slows_spread():
    dry, wet = _fire_cfg(humidity_pct=10.0), _fire_cfg(humidity_pct=90.0)
    assert fire.base_rate(wet) < fire.base_rate(dry)
    veg = np.zeros((N, N), dtype=np.int8)
    z = np.zeros((N, N), dtype=np.float32)
    assert np.all(fire.spread_table(wet, z, veg)[0][2:-2, 2:-2] < fire.spread_table(dry, z, veg)[0][2:-2, 2:-2])
    dry_totals = [_burn(dry, s, TICKS).ignited_total for s in SEEDS]
    wet_totals = [_burn(wet, s, TICKS).ignited_total for s in SEEDS]
    assert np.mean(dry_totals) > 2 * np.mean(wet_totals), (dry_totals, wet_totals)


def test_humidity_term_matches_the_wang_formula():
    cfg = _fire_cfg(humidity_pct=30.0, wind_speed_ms=0.0, temperature_c=20.0)
    f = cfg.fire
    expect = f.coef_temperature * 20.0 + f.coef_humidity * 70.0 + f.r0_offset
    assert fire.base_rate(cfg) == pytest.approx(expect)
    # one Beaufort-scale step: 0.836 * B^1.5 m/s is force B
    assert fire.beaufort(0.836 * 4**1.5) == pytest.approx(4.0)


def test_no_spread_when_base_rate_is_not_positive_and_burn_lasts_burn_ticks():
    cfg = _fire_cfg(temperature_c=0.0, humidity_pct=100.0, wind_speed_ms=0.0)
    assert fire.base_rate(cfg) <= 0
    bt = cfg.vegetation.burn_ticks["forest"]
    state = init_state(cfg, 0)
    actions = Actions.stay(0)
    assert state.cells[C, C] == fire.BURNING and state.ignited_total == 1
    for t in range(bt):
        assert state.cells[C, C] == fire.BURNING, t
        state, ev = step(state, actions, 0, inplace=True)
        assert ev.ignited == 0
    assert state.cells[C, C] == fire.BURNED
    assert np.count_nonzero(state.cells == fire.BURNING) == 0
    assert np.count_nonzero(state.cells == fire.BURNED) == 1


@pytest.mark.parametrize("seed", [0, 1])
def test_non_vegetated_cells_never_burn(seed):
    cfg = Config().replace(
        world={"grid": 80, "ticks": 150, "ignitions": 6, "ignition_min_base_distance": 10, "cluster_radius": 2},
        fire={"temperature_c": 35.0, "humidity_pct": 15.0, "wind_speed_ms": 6.0},
        vegetation={"density": 0.5, "kind": "mixed"}, drones={"count": 0})
    state = init_state(cfg, seed)
    bare = state.static.vegetation == -1
    assert 0.45 < bare.mean() < 0.55
    assert np.all(state.cells[bare] == fire.EMPTY)
    assert np.all(state.cells[~bare] != fire.EMPTY)
    actions = Actions.stay(0)
    ever = np.zeros_like(bare)
    for _ in range(150):
        state, _ = step(state, actions, seed, inplace=True)
        ever |= state.cells == fire.BURNING
        assert np.all(state.cells[bare] == fire.EMPTY)
    assert np.count_nonzero(state.cells == fire.BURNED) > 50  # the fire did spread
    assert not ever[bare].any()


def test_vegetation_types_are_indices_into_vegetation_types():
    cfg = Config().replace(world={"grid": 64}, vegetation={"density": 0.7, "kind": "mixed"})
    veg = init_state(cfg.replace(drones={"count": 0}), 3).static.vegetation
    assert set(np.unique(veg).tolist()) <= {-1, *range(len(VEGETATION_TYPES))}
    assert np.mean(veg >= 0) == pytest.approx(0.7, abs=0.01)


def test_explicit_ignitions_start_burning_and_bare_ones_are_dropped():
    cfg = _fire_cfg().replace(world={"ignitions": [[3, 4], [10, 2], [0, 0]]}, vegetation={"density": 1.0})
    s = init_state(cfg, 0)
    assert s.ignited_total == 3
    assert [s.cells[4, 3], s.cells[2, 10], s.cells[0, 0]] == [fire.BURNING] * 3
    assert s.fuel_left[4, 3] == cfg.vegetation.burn_ticks["forest"]
    assert np.count_nonzero(s.cells == fire.BURNING) == 3
    sparse = _fire_cfg().replace(world={"ignitions": [[x, 5] for x in range(N)]}, vegetation={"density": 0.5})
    s = init_state(sparse, 0)
    veg_row = s.static.vegetation[5] >= 0
    np.testing.assert_array_equal(s.cells[5] == fire.BURNING, veg_row)
    assert s.ignited_total == np.count_nonzero(veg_row)


def test_repeated_explicit_ignition_counts_once():
    cfg = _fire_cfg().replace(world={"ignitions": [[C, C], [C, C], [C + 1, C]]})
    s = init_state(cfg, 0)
    assert np.count_nonzero(s.cells == fire.BURNING) == 2
    assert s.ignited_total == 2
