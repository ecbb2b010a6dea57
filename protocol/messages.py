"""Builders for every other message of the protocol (standard common.xml ones and our small events).

Each ``*_frame`` function takes the sender's :class:`~protocol.codec.Encoder` and returns one packed,
range-checked MAVLink 2 frame.  Decoding is :meth:`protocol.codec.Decoder.decode` (the message object's
fields are the ones named here).  Standard messages and how we fill them:

* HEARTBEAT (1 Hz or once per tick, every process): ``type`` MAV_TYPE_QUADROTOR for a drone's vehicle
  (the world, component 1), MAV_TYPE_ONBOARD_CONTROLLER for a drone's agent (component 191),
  MAV_TYPE_GCS for world/trainer/viewer; ``autopilot`` MAV_AUTOPILOT_GENERIC for vehicles else
  MAV_AUTOPILOT_INVALID; ``custom_mode`` = EMBER_MODE; ``system_status`` MAV_STATE_*.
* LOCAL_POSITION_NED (protocol.gcs, for ground stations): x = north = cell y * cell size (m), y = east =
  cell x * cell size (m), z = -altitude (m); velocities in m/s.
* A drone's telemetry for ground stations (its copter HEARTBEAT, positions, SYS_STATUS, BATTERY_STATUS) is
  built for the whole swarm at once by protocol.gcs.GroundView.
* STATUSTEXT: events for humans (severity MAV_SEVERITY_*, at most 50 ASCII characters).
"""

from __future__ import annotations

import functools
import struct

from protocol import constants as C
from protocol import specs
from protocol.codec import Encoder, Layout, layout, mavlink
from protocol.errors import ProtocolError

M = mavlink


@functools.cache
def _message(message: str) -> tuple[specs.MessageSpec, Layout, dict]:
    """The spec, the layout and each field's value when none is given (XML order) of our message ``message``."""
    spec = specs.BY_NAME.get(message)
    if spec is None:
        raise ValueError(f"{message!r} is not one of our messages: {sorted(specs.BY_NAME)}")
    lay = layout(spec.msgid)
    cls = lay.cls
    lengths = (cls.array_lengths[o] for o in cls.orders)
    defaults = {name: b"" if ftype == "char" else [0] * n if n else 0
                for name, ftype, n in zip(cls.fieldnames, cls.fieldtypes, lengths, strict=True)}
    return spec, lay, defaults


def frame(enc, message: str, /, **values) -> bytes:
    """One frame of our message ``message`` (emberswarm.xml), its fields by name: a field left out is 0 (an
    empty string, an array of zeros), so a field added to the XML needs no change here or in any caller that
    has no value for it.  Checked against the message's spec (protocol.specs: its sender and its ranges)
    before it is packed.  ``enc``: the sender's Encoder, or a pymavlink MAVLink object (its srcSystem)."""
    spec, lay, defaults = _message(message)
    if not values.keys() <= defaults.keys():
        raise TypeError(f"{message} has no field {sorted(values.keys() - defaults.keys())}")
    args = [values.get(name, default) for name, default in defaults.items()]
    sysid = enc.sysid if isinstance(enc, Encoder) else enc.srcSystem
    why = spec.error(lay.fields(*args), sysid)  # the checks read the fields by name, no message object needed
    if why is not None:
        raise ProtocolError("out_of_range", why)
    try:
        if not isinstance(enc, Encoder):
            return bytes(lay.cls(*args).pack(enc))
        payload = lay.payload(args)
    except struct.error as err:
        raise ProtocolError("out_of_range", f"{message}: {err}") from None
    return enc.frame(lay, payload)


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


def statustext_frame(enc: Encoder, text: str, severity: int = M.MAV_SEVERITY_INFO) -> bytes:
    raw = text.encode("ascii", "replace")
    if len(raw) > 50:
        raise ProtocolError("too_long", "STATUSTEXT holds at most 50 characters")
    return enc.pack_fields(M.MAVLINK_MSG_ID_STATUSTEXT, int(severity), raw, 0, 0)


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
    return frame(enc, "EMBER_FIRE_DETECTION", tick=int(tick), x=int(x), y=int(y), burning=int(burning),
                 radius=int(radius))


def map_gossip_frame(enc: Encoder, tick: int, origin: int, hops: int, x: int, y: int, burning: int) -> bytes:
    """EMBER_MAP_GOSSIP: one drone's map report of one tick, as a drone passes it on (sysid = sender)."""
    return frame(enc, "EMBER_MAP_GOSSIP", tick=int(tick), origin=int(origin), hops=int(hops), x=int(x), y=int(y),
                 burning=int(burning))


def payload_drop_frame(enc: Encoder, tick: int, x: int, y: int, radius: int, payload_left: int,
                       extinguished: int) -> bytes:
    return frame(enc, "EMBER_PAYLOAD_DROP", tick=int(tick), x=int(x), y=int(y), radius=int(radius),
                 payload_left=int(payload_left), extinguished=int(extinguished))


def join_request_frame(enc: Encoder, nonce: int, role: int = C.ROLE_DRONE, requested_id: int = 0,
                       name: str = "") -> bytes:
    raw = name.encode("ascii", "replace")
    if len(raw) > 16:
        raise ProtocolError("too_long", "join name holds at most 16 characters")
    return frame(enc, "EMBER_JOIN_REQUEST", nonce=int(nonce), protocol_version=C.PROTOCOL_VERSION,
                 requested_id=int(requested_id), role=int(role), name=raw)


def join_reply_frame(enc: Encoder, nonce: int, tick: int, grid: int, drone_id: int, status: int,
                     drones: int) -> bytes:
    return frame(enc, "EMBER_JOIN_REPLY", nonce=int(nonce), tick=int(tick), grid=int(grid),
                 protocol_version=C.PROTOCOL_VERSION, drone_id=int(drone_id), status=int(status), drones=int(drones))


def tick_frame(enc: Encoder, tick: int, episode: int, time_ms: int, drones: int, flags: int = 0) -> bytes:
    return frame(enc, "EMBER_TICK", tick=int(tick), episode=int(episode), time_ms=int(time_ms) & 0xFFFFFFFF,
                 drones=int(drones), flags=int(flags))
