"""An unchosen base radius widens to hold the swarm (issue 46: `run --drones 250 --grid 1000` stopped with
`drones.base_radius = 6.0 holds 113 cells`); a chosen one is kept, and the world still refuses it."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.base import RADIUS_STEP, disc_cells, disc_count, smallest_radius
from core.config import ConfigError, DroneConfig, base_radius_note, load
from world.state import base_cells, init_state


@settings(max_examples=60, deadline=None)
@given(st.integers(8, 120), st.data())
def test_the_smallest_radius_holds_the_count_and_a_step_less_does_not(grid, data):
    cx, cy = data.draw(st.integers(0, grid - 1)), data.draw(st.integers(0, grid - 1))  # corners clip the disc
    count = data.draw(st.integers(1, min(grid * grid, 400)))
    r = smallest_radius(cx, cy, grid, count)
    cells = len(disc_cells(cx, cy, r, grid)[0])
    assert cells >= count and disc_count(cx, cy, r, grid) == cells  # the count is the world's list's length
    if count > 1:  # one cell is the base cell itself, radius 0
        assert len(disc_cells(cx, cy, r - RADIUS_STEP, grid)[0]) < count


def test_a_swarm_the_default_base_cannot_hold_gets_the_smallest_base_that_holds_it(tmp_path):
    cfg = load(None, {"drones": {"count": 250}, "world": {"grid": 1000}})
    held = len(base_cells(cfg)[0])
    assert held >= 250 and cfg.drones.base_radius > DroneConfig().base_radius
    narrower = cfg.replace(drones={"base_radius": cfg.drones.base_radius - RADIUS_STEP})
    assert len(base_cells(narrower)[0]) < 250
    init_state(cfg, 0)  # the world takes it
    note = base_radius_note(cfg)
    assert note is not None and "holds 113 cells, too few for 250 drones" in note
    assert f"using {cfg.drones.base_radius:g}" in note


def test_a_swarm_that_fits_and_a_chosen_radius_are_left_alone(tmp_path):
    cfg = load(None, {"drones": {"count": 50}, "world": {"grid": 300}})
    assert cfg.drones.base_radius == DroneConfig().base_radius and base_radius_note(cfg) is None
    chosen = tmp_path / "s.toml"
    chosen.write_text("[drones]\nbase_radius = 6.0\n")
    cfg = load(chosen, {"drones": {"count": 250}, "world": {"grid": 1000}})
    assert cfg.drones.base_radius == 6.0 and base_radius_note(cfg) is None
    with pytest.raises(ConfigError, match="drones.base_radius = 6.0 holds 113 cells"):
        init_state(cfg, 0)


def test_the_config_stays_numpy_free():
    """core.config counts the base in pure Python: `emberswarm agent` pins BLAS threads before numpy loads."""
    import subprocess
    import sys

    code = ("import sys; from core.config import load; load(None, {'drones': {'count': 250}, 'world': {'grid': 1000}});"
            " print('numpy' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          timeout=60).stdout.strip() == "False"
