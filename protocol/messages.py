"""Builders for every other message of the protocol (standard common.xml ones and our small events).

Each ``*_frame`` function takes the sender's :class:`~protocol.codec.Encoder` and returns one packed,
range-checked MAVLink 2 frame.  Decoding is :meth:`protocol.codec.Decoder.decode` (the message object's
fields are the ones named here).  Standard messages and how we fill them:

* HEARTBEAT (1 Hz or once per tick, every process): ``type`` MAV_TYPE_QUADROTOR for a drone's vehicle
  (the world, component 1), MAV_TYPE_ONBOARD_CONTROLLER for a drone's agent (component 191),
  MAV_TYPE_GCS for world/trainer/viewer; ``autopilot`` MAV_AUTOPILOT_GENERIC for vehicles else
  MAV_AUTOPILOT_INVALID; ``custom_mode`` = EMBER_MODE; ``system_status`` MAV_STATE_*.
* LOCAL_POSITION_NED: x = north = cell y * cell size (m), y = east = cell x * cell size (m),
  z = -altitude (m); velocities in m/s per tick period.
* BATTERY_STATUS: ``battery_remaining`` in % (energy / 100, rounded), other fields "unknown" values.
* STATUSTEXT: events for humans (severity MAV_SEVERITY_*, at most 50 ASCII characters).
"""

from __future__ import annotations

from protocol import constants as C
from protocol.codec import Encoder, mavlink
from protocol.errors import ProtocolError

M = mavlink


def heartbeat_frame(enc: Encoder, mode: int = 0, status: int | None = None) -> bytes:
    if enc.compid == C.COMP_AGENT:
        mav_type, autopilot = M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID
    elif C.DRONE_ID_MIN <= enc.sysid <= C.DRONE_ID_MAX:
        mav_type, autopilot = M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC
    else:
        mav_type, autopilot = M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID
    if status is None:
        status = M.MAV_STATE_CRITICAL if mode == 3 else M.MAV_STATE_ACTIVE
    base_mode = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED if mav_type == M.MAV_TYPE_QUADROTOR else 0
    return enc.pack_fields(M.MAVLINK_MSG_ID_HEARTBEAT, mav_type, autopilot, base_mode, int(mode), int(status), 3)


def local_position_frame(enc: Encoder, time_boot_ms: int, x: int, y: int, cell_size_m: float,
                         altitude_m: float = 30.0, vx_east: float = 0.0, vy_north: float = 0.0) -> bytes:
    """Cell (x east, y north) as LOCAL_POSITION_NED metres (x north, y east, z down)."""
    return enc.pack(M.MAVLink_local_position_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF, y * cell_size_m, x * cell_size_m, -altitude_m, vy_north, vx_east, 0.0))


def battery_frame(enc: Encoder, energy: int, volts_mv: int | None = None) -> bytes:
    """BATTERY_STATUS of a drone; ``energy`` in ENERGY_QUANTUM steps (0..10000); ``volts_mv`` the whole
    battery's voltage, in cell 0 as MAVLink asks when cells are not measured (unknown: all UINT16_MAX)."""
    if not 0 <= energy <= C.MAX_ENERGY:
        raise ProtocolError("out_of_range", f"energy {energy} outside 0..{C.MAX_ENERGY}")
    cells = [0xFFFF] * 10
    if volts_mv is not None:
        cells[0] = min(int(volts_mv), 0xFFFE)
    return enc.pack_fields(M.MAVLINK_MSG_ID_BATTERY_STATUS,
                           0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 0x7FFF, cells, -1, -1, -1,
                           int(round(energy / 100)), 0, 0, [0, 0, 0, 0], 0, 0)


def statustext_frame(enc: Encoder, text: str, severity: int = M.MAV_SEVERITY_INFO) -> bytes:
    raw = text.encode("ascii", "replace")
    if len(raw) > 50:
        raise ProtocolError("too_long", "STATUSTEXT holds at most 50 characters")
    return enc.pack_fields(M.MAVLINK_MSG_ID_STATUSTEXT, int(severity), raw, 0, 0)


def copter_heartbeat_frame(enc: Encoder, custom_mode: int, flying: bool, status: int) -> bytes:
    """A drone's HEARTBEAT for ground stations: an ArduPilot copter (the convention MAVProxy, MAVSDK and
    QGroundControl all map modes for), ``custom_mode`` one of ArduCopter's flight modes (protocol.gcs)."""
    base_mode = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if flying else 0)
    return enc.pack_fields(M.MAVLINK_MSG_ID_HEARTBEAT, M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode,
                           int(custom_mode), int(status), 3)


def commanded_id(command) -> int:
    """What a COMMAND_ACK of ``command`` names: a COMMAND_LONG's or COMMAND_INT's command, or for SET_MODE
    (which has none) its message id, as ArduPilot answers it."""
    return int(command.get_msgId()) if command.get_type() == "SET_MODE" else int(command.command)


def command_ack_frame(enc: Encoder, command, result: int) -> bytes:
    """COMMAND_ACK of a decoded COMMAND_LONG, COMMAND_INT or SET_MODE ``command``, from ``enc``'s system back
    to its sender."""
    return enc.pack_fields(M.MAVLINK_MSG_ID_COMMAND_ACK, commanded_id(command), int(result), 0, 0,
                           command.get_srcSystem(), command.get_srcComponent())


def fire_detection_frame(enc: Encoder, tick: int, x: int, y: int, burning: int, radius: int = 3) -> bytes:
    """``burning`` is the 7x7 bit field (observation_codec.pack_mask)."""
    return enc.pack(M.MAVLink_ember_fire_detection_message(int(tick), int(x), int(y), int(burning), int(radius)))


def map_gossip_frame(enc: Encoder, tick: int, origin: int, hops: int, x: int, y: int, burning: int) -> bytes:
    """EMBER_MAP_GOSSIP: one drone's map report of one tick, as a drone passes it on (sysid = sender)."""
    return enc.pack(M.MAVLink_ember_map_gossip_message(int(tick), int(origin), int(hops), int(x), int(y),
                                                        int(burning)))


def payload_drop_frame(enc: Encoder, tick: int, x: int, y: int, radius: int, payload_left: int,
                       extinguished: int) -> bytes:
    return enc.pack(M.MAVLink_ember_payload_drop_message(int(tick), int(x), int(y), int(radius),
                                                         int(payload_left), int(extinguished)))


def join_request_frame(enc: Encoder, nonce: int, role: int = C.ROLE_DRONE, requested_id: int = 0,
                       name: str = "") -> bytes:
    raw = name.encode("ascii", "replace")
    if len(raw) > 16:
        raise ProtocolError("too_long", "join name holds at most 16 characters")
    return enc.pack(M.MAVLink_ember_join_request_message(int(nonce), C.PROTOCOL_VERSION, int(requested_id),
                                                         int(role), raw))


def join_reply_frame(enc: Encoder, nonce: int, tick: int, grid: int, drone_id: int, status: int,
                     drones: int) -> bytes:
    return enc.pack(M.MAVLink_ember_join_reply_message(int(nonce), int(tick), int(grid), C.PROTOCOL_VERSION,
                                                       int(drone_id), int(status), int(drones)))


def tick_frame(enc: Encoder, tick: int, episode: int, time_ms: int, drones: int, flags: int = 0) -> bytes:
    return enc.pack(M.MAVLink_ember_tick_message(int(tick), int(episode), int(time_ms) & 0xFFFFFFFF,
                                                 int(drones), int(flags)))
