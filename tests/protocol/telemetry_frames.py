"""A drone's telemetry frames packed one by one, as the bridge built them before protocol.gcs built them for the
whole swarm at once: the references of the golden file (conftest's frame pool) and of test_gcs's
batched-telemetry test."""

from __future__ import annotations

from protocol.codec import Encoder
from protocol.codec import mavlink as M


def battery_frame(enc: Encoder, energy: int, volts_mv: int | None = None) -> bytes:
    """BATTERY_STATUS of a drone; ``energy`` in ENERGY_QUANTUM steps (0..10000); ``volts_mv`` the whole
    battery's voltage, in cell 0 as MAVLink asks when cells are not measured (unknown: all UINT16_MAX)."""
    cells = [0xFFFF] * 10
    if volts_mv is not None:
        cells[0] = min(int(volts_mv), 0xFFFE)
    return enc.pack_fields(M.MAVLINK_MSG_ID_BATTERY_STATUS,
                           0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 0x7FFF, cells, -1, -1, -1,
                           int(round(energy / 100)), 0, 0, [0, 0, 0, 0], 0, 0)


def copter_heartbeat_frame(enc: Encoder, custom_mode: int, flying: bool, status: int) -> bytes:
    """A drone's HEARTBEAT for ground stations: an ArduPilot copter (the convention MAVProxy, MAVSDK and
    QGroundControl all map modes for), ``custom_mode`` one of ArduCopter's flight modes (protocol.gcs)."""
    base_mode = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if flying else 0)
    return enc.pack_fields(M.MAVLINK_MSG_ID_HEARTBEAT, M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode,
                           int(custom_mode), int(status), 3)
