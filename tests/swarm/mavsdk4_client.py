"""A native MAVSDK 4 ground station, run as its own process by test_swarm_ground_stations.py (MAVSDK 4 shares
the import name ``mavsdk`` with the MAVSDK-Python 3 of the main venv, so it lives in .venv/mavsdk4 on
PYTHONPATH).  It attaches to the first autopilot it hears on ``URL``, asks what an operator's first minute
asks, and prints one JSON line of what it got; every call's error is recorded, never raised, so the line
comes whatever the vehicle answers.  A crash of MAVSDK itself (it aborted on a denied hold before issue 45)
shows as the process's exit status.

    PYTHONPATH=.venv/mavsdk4 python tests/swarm/mavsdk4_client.py udpin://0.0.0.0:14550
"""

from __future__ import annotations

import json
import math
import sys
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import FlightMode, Telemetry

ATTACH_S = 30.0  # the mission starts its drones while this waits
STATE_S = 10.0  # for each streamed state to arrive
MODE_S = 5.0  # for a commanded mode to show in the heartbeats


def _until(read, ok, seconds: float):
    """``read()`` until ``ok`` of it, or the last value after ``seconds``."""
    deadline = time.monotonic() + seconds
    value = read()
    while not ok(value) and time.monotonic() < deadline:
        time.sleep(0.1)
        value = read()
    return value


def _call(fn) -> str:
    """An action's result name: SUCCESS, or the ActionError's result (DENIED, UNSUPPORTED, TIMEOUT, ...)."""
    try:
        return fn().name
    except Exception as err:  # ActionError carries the result; anything else is named as it is
        result = getattr(err, "_result", None) or getattr(err, "result", None)
        return getattr(result, "name", None) or f"{type(err).__name__}: {err}"


def main(url: str) -> dict:
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    out: dict = {"connection": mavsdk.add_any_connection(url).name}
    system = mavsdk.first_autopilot(ATTACH_S)
    if system is None:
        return {**out, "attached": False}
    telemetry, action, param = Telemetry(system), Action(system), Param(system)
    out.update(attached=True, system_id=system.get_system_id())
    out["in_air"] = _until(telemetry.in_air, bool, STATE_S)
    gps = _until(telemetry.gps_info, lambda g: g.num_satellites > 0, STATE_S)
    out["gps"] = {"num_satellites": gps.num_satellites, "fix_type": gps.fix_type.name}
    home = _until(telemetry.home, lambda h: math.isfinite(h.latitude_deg) and h.latitude_deg != 0, STATE_S)
    out["home"] = [home.latitude_deg, home.longitude_deg]
    params = param.get_all_params()
    out["params"] = sorted([p.name for p in params.int_params] + [p.name for p in params.float_params])
    out["hold"] = _call(action.hold)
    out["mode_after_hold"] = _until(telemetry.flight_mode, lambda m: m == FlightMode.HOLD, MODE_S).name
    out["arm"] = _call(action.arm)
    out["rtl"] = _call(action.return_to_launch)
    out["mode_after_rtl"] = _until(telemetry.flight_mode, lambda m: m == FlightMode.RETURN_TO_LAUNCH, MODE_S).name
    out["armed"] = telemetry.armed()
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1])), flush=True)
