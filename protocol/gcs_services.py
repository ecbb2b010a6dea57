"""The services a ground station asks each vehicle for when it connects (pure: no I/O).

QGroundControl downloads the parameters and the mission at connect and waits at its progress bar until they
come; MAVSDK asks for AUTOPILOT_VERSION and HOME_POSITION and keeps time with TIMESYNC; MAVProxy tries
MAVFTP first.  Each function answers one request with the frames drone ``enc`` sends back
(:meth:`protocol.gcs.GroundView.handle` picks the drones); docs/MAVLINK.md, "Connect-time services".
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from protocol.codec import Encoder, mavlink

M = mavlink

# The drones' parameters: the name a ground station shows (MAVLink's param_id: at most 16 characters) -> the
# [drones] key of core.config.  Every per-drone setting; all read-only here (the world owns them, so a
# PARAM_SET is answered with the value as it stays, as the parameter protocol asks).
PARAMS = {"PAYLOAD": "payload", "COOLDOWN_TICKS": "cooldown_ticks", "DETECT_RADIUS": "detect_radius",
          "SUPPRESS_RADIUS": "suppress_radius", "SEEN_RADIUS": "seen_radius", "MOVE_COST": "move_cost",
          "HOVER_COST": "hover_cost", "RTL_BATTERY": "return_battery", "RTL_WHEN_EMPTY": "return_when_empty",
          "BASE_RADIUS": "base_radius"}
SWARM_WIDE = ("count", "base_x", "base_y")  # [drones] keys that are not one drone's (the base is HOME_POSITION)
# What the drones can do, in AUTOPILOT_VERSION: MAVLink 2, COMMAND_INT, the mission protocol with
# MISSION_ITEM_INT, integer parameters sent as their value cast to float (ArduPilot's convention).
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
# MAVFTP's payload header (seq, session, opcode, size, req_opcode, burst_complete, padding, offset).
FTP_HEADER = struct.Struct("<HBBBBBBI")
FTP_PAYLOAD = 251
FTP_SESSION_OPS = (M.MAV_FTP_OPCODE_TERMINATESESSION, M.MAV_FTP_OPCODE_RESETSESSION)


@dataclass(frozen=True)
class Param:
    name: str
    value: float
    type: int  # MAV_PARAM_TYPE


def params_from_config(cfg: dict) -> tuple[Param, ...]:
    """The parameters of a resolved config (Config.to_dict()), in index order, typed as ArduPilot types what
    it sends: INT32 for whole numbers and flags (0 / 1), REAL32 for the rest (MAVSDK drops a UINT8)."""
    drones = cfg["drones"]
    return tuple(Param(name, float(drones[key]), M.MAV_PARAM_TYPE_INT32 if isinstance(drones[key], int)
                       else M.MAV_PARAM_TYPE_REAL32) for name, key in PARAMS.items())


def text_field(field) -> str:
    """A char[] field as pymavlink hands it over (str or bytes), without its NUL padding."""
    return (field.decode("ascii", "replace") if isinstance(field, bytes) else str(field)).split("\0", 1)[0]


def param_value_frame(enc: Encoder, params: tuple[Param, ...], index: int) -> bytes:
    p = params[index]
    return enc.pack(M.MAVLink_param_value_message(p.name.encode("ascii"), p.value, p.type, len(params), index))


def param_index(params: tuple[Param, ...], msg) -> int | None:
    """The parameter a PARAM_REQUEST_READ (by index, or by name when the index is -1) or PARAM_SET names."""
    index = int(getattr(msg, "param_index", -1))
    if index >= 0:
        return index if index < len(params) else None
    name = text_field(msg.param_id)
    return next((i for i, p in enumerate(params) if p.name == name), None)


def parameters(enc: Encoder, params: tuple[Param, ...], msg) -> tuple[list[bytes], bool]:
    """(frames, whether the parameter exists).  PARAM_REQUEST_LIST: every PARAM_VALUE, each index once;
    PARAM_REQUEST_READ and PARAM_SET: the one named (PARAM_SET leaves it as it is).  A parameter that does not
    exist gets PARAM_ERROR DOES_NOT_EXIST with the request's name and index, as ArduPilot answers since it
    adopted PARAM_ERROR (ArduPilot PR 31062; before it, and PX4 before its own, said nothing and let the
    ground station time out)."""
    if msg.get_type() == "PARAM_REQUEST_LIST":
        return [param_value_frame(enc, params, i) for i in range(len(params))], True
    i = param_index(params, msg)
    if i is not None:
        return [param_value_frame(enc, params, i)], True
    name = msg.param_id if isinstance(msg.param_id, bytes) else str(msg.param_id).encode("ascii", "replace")
    return [enc.pack(M.MAVLink_param_error_message(msg.get_srcSystem(), msg.get_srcComponent(), name[:16],
                                                   int(getattr(msg, "param_index", -1)),
                                                   M.MAV_PARAM_ERROR_DOES_NOT_EXIST))], False


def mission(enc: Encoder, msg) -> list[bytes]:
    """The mission protocol of a drone that flies no uploaded mission: an empty list to download, and an
    upload refused with MISSION_ACK UNSUPPORTED (clearing it, which it already is, accepted)."""
    to = (msg.get_srcSystem(), msg.get_srcComponent())
    kind = int(getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION))
    if msg.get_type() == "MISSION_REQUEST_LIST":
        return [enc.pack(M.MAVLink_mission_count_message(*to, 0, kind))]
    result = M.MAV_MISSION_ACCEPTED if msg.get_type() == "MISSION_CLEAR_ALL" else M.MAV_MISSION_UNSUPPORTED
    return [enc.pack(M.MAVLink_mission_ack_message(*to, result, kind))]


def autopilot_version_frame(enc: Encoder) -> bytes:
    """AUTOPILOT_VERSION: the capabilities above; uid = the drone id (no software versions to report)."""
    return enc.pack(M.MAVLink_autopilot_version_message(CAPABILITIES, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                        enc.sysid))


def timesync_frame(enc: Encoder, msg, now_ns: int) -> bytes | None:
    """The answer to a TIMESYNC request (tc1 = 0): our clock in tc1, the request's ts1 echoed; None for an
    answer (tc1 != 0), which needs none."""
    if int(msg.tc1) != 0:
        return None
    return enc.pack(M.MAVLink_timesync_message(int(now_ns), int(msg.ts1)))


def ftp_reply_frame(enc: Encoder, msg) -> bytes:
    """MAVFTP: the drones hold no files.  A NAK (UnknownCommand) for every operation, so that a ground station
    gives up at once instead of retrying; closing or resetting a session is ACKed."""
    seq, session, opcode = FTP_HEADER.unpack_from(bytes(msg.payload[:FTP_HEADER.size]))[:3]
    if opcode in FTP_SESSION_OPS:
        reply, size, data = M.MAV_FTP_OPCODE_ACK, 0, b""
    else:
        reply, size, data = M.MAV_FTP_OPCODE_NAK, 1, bytes([M.MAV_FTP_ERR_UNKNOWNCOMMAND])
    payload = FTP_HEADER.pack((seq + 1) & 0xFFFF, session, reply, size, opcode, 0, 0, 0) + data
    return enc.pack(M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                            list(payload.ljust(FTP_PAYLOAD, b"\0"))))
