"""observe(): the 7x7 sensing window and 5x5 rho patches of one drone; the seen map; deposits."""

from __future__ import annotations

import numpy as np
import pytest

from core.actions import STAY, Actions
from core.config import Config
from core.observation import PATCH, RHO_QUANTUM, WINDOW
from world import fire
from world.sensing import observe
from world.state import init_state
from world.step import step

R = WINDOW // 2
P = PATCH // 2


def _state(grid=30, count=3):
    cfg = Config().replace(world={"grid": grid, "ticks": 10, "ignitions": 0}, drones={"count": count},
                           vegetation={"density": 1.0})
    return cfg, init_state(cfg, 0)


@pytest.mark.parametrize("pos", [(0, 0), (29, 29), (1, 28), (29, 2), (15, 0)])
def test_out_of_grid_cells_read_seen_not_burning_zero_rho(pos):
    _, s = _state()
    s.x[0], s.y[0] = pos
    s.x[1:], s.y[1:] = [10, 20], [15, 15]
    s.cells[:] = fire.BURNING
    s.seen[:] = False
    s.rho_fire[:] = 1.0
    s.rho_cov[:] = 2.0
    obs = observe(s, np.array([0]))
    assert len(obs) == 1 and obs.drone_id.tolist() == [1]
    dy, dx = np.meshgrid(np.arange(-R, R + 1), np.arange(-R, R + 1), indexing="ij")
    wx, wy = pos[0] + dx, pos[1] + dy
    inside = (wx >= 0) & (wx < 30) & (wy >= 0) & (wy < 30)
    assert (~inside).any()
    np.testing.assert_array_equal(obs.seen[0], ~inside)
    np.testing.assert_array_equal(obs.burning[0], inside)
    pin = inside[R - P:R + P + 1, R - P:R + P + 1]
    np.testing.assert_array_equal(obs.rho_fire[0], np.where(pin, round(1.0 / RHO_QUANTUM), 0))
    np.testing.assert_array_equal(obs.rho_cov[0], np.where(pin, round(2.0 / RHO_QUANTUM), 0))
    assert not obs.drones[0].any()


def test_window_orientation_rows_grow_north_columns_grow_east():
    _, s = _state()
    s.x[:], s.y[:] = [10, 11, 20], [10, 12, 20]  # drone 1 is 1 east and 2 north of drone 0
    s.cells[10 + 3, 10 - 2] = fire.BURNING  # 2 west, 3 north of drone 0
    s.seen[10 - 1, 10 + 3] = True  # 3 east, 1 south
    s.rho_fire[10 + 1, 10 + 2] = 0.5  # 2 east, 1 north
    obs = observe(s)
    assert obs.burning[0].sum() == 1 and obs.burning[0, R + 3, R - 2]
    assert obs.seen[0].sum() == 1 and obs.seen[0, R - 1, R + 3]
    assert obs.rho_fire[0, P + 1, P + 2] == 500 and obs.rho_fire[0].sum() == 500
    assert obs.drones[0].sum() == 1 and obs.drones[0, R + 2, R + 1]
    assert obs.drones[1].sum() == 1 and obs.drones[1, R - 2, R - 1]
    assert not obs.drones[2].any()  # drone 2 is far away
    assert obs.x.tolist() == [10, 11, 20] and obs.y.tolist() == [10, 12, 20]


def test_rows_of_the_batch_equal_a_single_drone_observation():
    _, s = _state()
    s.x[:], s.y[:] = [3, 4, 5], [3, 4, 3]
    s.rho_cov[2:8, 2:8] = np.arange(36, dtype=np.float32).reshape(6, 6) / 10
    s.cells[5, 6] = fire.BURNING
    full = observe(s)
    for i in range(3):
        one = observe(s, np.array([i]))
        part = full.rows([i])
        for f in ("drone_id", "x", "y", "rho_fire", "rho_cov", "seen", "burning", "drones", "payload", "energy",
                  "cooldown", "mode"):
            np.testing.assert_array_equal(getattr(one, f), getattr(part, f), err_msg=f)


def test_seen_map_and_coverage_deposit_follow_the_drones():
    cfg, s = _state(count=1)
    s.x[0], s.y[0] = 15, 15
    s, ev = step(s, Actions(np.array([STAY]), np.array([False])), 0)
    r = cfg.drones.seen_radius
    expect = np.zeros_like(s.seen)
    expect[15 - r:15 + r + 1, 15 - r:15 + r + 1] = True
    np.testing.assert_array_equal(s.seen, expect)
    assert ev.newly_seen == (2 * r + 1) ** 2
    cr = cfg.pheromone.cov_deposit_radius
    box = s.rho_cov[15 - cr:15 + cr + 1, 15 - cr:15 + cr + 1]
    assert np.all(box > 0) and s.rho_cov[15, 15] > 0
    # deposit then evaporation (fields were empty, so no diffusion yet)
    assert s.rho_cov[15, 15] == pytest.approx(cfg.pheromone.cov_deposit * cfg.pheromone.evap_cov, rel=1e-5)
    s, ev = step(s, Actions(np.array([STAY]), np.array([False])), 0)
    assert ev.newly_seen == 0


def test_detected_fire_receives_fire_pheromone():
    cfg, s = _state(count=1)
    s.x[0], s.y[0] = 15, 15
    s.cells[17, 18] = fire.BURNING  # 3 east, 2 north: inside the detection window
    s.fuel_left[17, 18] = 30
    s.cells[15, 19] = fire.BURNING  # 4 east: outside
    s.fuel_left[15, 19] = 30
    s, ev = step(s, Actions(np.array([STAY]), np.array([False])), 0)
    assert ev.detected[0]
    assert 17 * 30 + 18 in ev.fire_deposits.tolist()
    assert 15 * 30 + 19 not in ev.fire_deposits.tolist()
    assert s.rho_fire[17, 18] == pytest.approx(cfg.pheromone.fire_deposit * cfg.pheromone.evap_fire, rel=1e-5)
    assert s.rho_fire[15, 19] == 0


def _detect_case(detect_radius: int):
    cfg = Config().replace(
        world={"grid": 30, "ticks": 10, "ignitions": 0}, drones={"count": 1, "detect_radius": detect_radius},
        vegetation={"density": 1.0}, fire={"temperature_c": 0.0, "humidity_pct": 100.0, "wind_speed_ms": 0.0})
    s = init_state(cfg, 0)
    s.x[0], s.y[0] = 15, 15
    s.cells[18, 18] = fire.BURNING  # Chebyshev distance 3 from the drone
    s.fuel_left[18, 18] = 30
    return step(s, Actions(np.array([STAY]), np.array([False])), 0)


def test_fire_at_the_detection_radius_is_detected():
    s, ev = _detect_case(3)
    assert ev.detected[0] and ev.fire_deposits.tolist() == [18 * 30 + 18]


def test_detect_radius_limits_detection():
    s, ev = _detect_case(1)
    assert not ev.detected[0]
    assert ev.fire_deposits.size == 0
    assert s.rho_fire.max() == 0
