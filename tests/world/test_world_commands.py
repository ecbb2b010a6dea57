"""world.commands: a ground station's RTL holds until the base services the drone; search is refused when the
battery or the payload would send the drone straight back."""

import numpy as np
import pytest

from core.actions import MODE_HOLD, MODE_RETURN, MODE_SEARCH, Actions
from core.config import Config
from world.commands import apply_command
from world.drones import in_base
from world.state import init_state
from world.step import step


def _state(drones: int = 3):
    cfg = Config().replace(world={"grid": 40, "ticks": 200, "ignitions": 0}, drones={"count": drones})
    return cfg, init_state(cfg, 1)


def test_rtl_holds_until_the_drone_is_serviced_then_it_searches_again():
    cfg, s = _state()
    far = Actions(np.full(3, 1, dtype=np.int64), np.zeros(3, dtype=bool))  # every drone flies one way
    for _ in range(15):
        s, _ = step(s, far, 1)
    assert not in_base(cfg, s.x[1:2], s.y[1:2])[0]
    assert apply_command(s, 2, "rtl") is None and s.mode[1] == MODE_RETURN
    for _ in range(200):
        s, _ = step(s, far, 1)
        if s.mode[1] != MODE_RETURN:
            break
        assert s.mode[0] != MODE_RETURN  # only drone 2 was commanded
    assert s.mode[1] == MODE_SEARCH and in_base(cfg, s.x[1:2], s.y[1:2])[0] and s.battery[1] == 1.0


def test_search_is_denied_on_a_low_battery_or_an_empty_payload_and_unknown_drones_are_not_flying():
    _, s = _state()
    s.battery[0] = 0.1
    assert apply_command(s, 1, "search") == "battery low"
    s.payload[1] = 0
    assert apply_command(s, 2, "search") == "payload empty"
    s.mode[2] = MODE_RETURN
    assert apply_command(s, 3, "search") is None and s.mode[2] == MODE_SEARCH
    assert apply_command(s, 4, "rtl") == "not flying"
    s.alive[2] = False
    assert apply_command(s, 3, "rtl") == "not flying"
    with pytest.raises(ValueError, match="unknown command 'land'"):
        apply_command(s, 1, "land")


def test_hold_keeps_the_drone_on_its_cell_dropping_nothing_until_search_and_a_low_battery_still_sends_it_home():
    cfg = Config().replace(world={"grid": 40, "ticks": 200, "ignitions": 3}, drones={"count": 3})
    s = init_state(cfg, 1)
    far = Actions(np.full(3, 1, dtype=np.int64), np.ones(3, dtype=bool))  # fly one way, ask to drop every tick
    for _ in range(10):
        s, _ = step(s, far, 1)
    assert apply_command(s, 2, "hold") is None and s.mode[1] == MODE_HOLD
    cell, payload, x0 = (int(s.x[1]), int(s.y[1])), int(s.payload[1]), int(s.x[0])
    for _ in range(20):
        battery = float(s.battery[1])
        s, events = step(s, far, 1)
        assert (int(s.x[1]), int(s.y[1])) == cell and s.mode[1] == MODE_HOLD and not events.dropped[1]
        assert np.isclose(battery - s.battery[1], cfg.drones.hover_cost)  # hovering, at the hover cost
    assert s.payload[1] == payload and s.x[0] != x0  # the others flew on
    assert apply_command(s, 2, "search") is None and s.mode[1] == MODE_SEARCH
    s, _ = step(s, far, 1)
    assert (int(s.x[1]), int(s.y[1])) != cell  # flying again
    assert apply_command(s, 2, "hold") is None
    s.battery[1] = cfg.drones.return_battery + cfg.drones.hover_cost / 2  # below the threshold after one hover
    s, _ = step(s, far, 1)
    assert s.mode[1] == MODE_RETURN
    s.battery[2] = 0.0
    assert apply_command(s, 3, "hold") == "battery low" and s.mode[2] != MODE_HOLD
