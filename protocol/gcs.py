"""What a ground station sees of a mission, in MAVLink's common dialect (pure: no I/O).

`emberswarm mavlink` (nodes/bridge.py) feeds :class:`GroundView` with the drones' observation
frames and the world's status, and sends what :meth:`GroundView.interval` returns over UDP or TCP.
Conventions (docs/MAVLINK.md):

* each drone is its own vehicle: system id = drone id, component 1 (MAV_COMP_ID_AUTOPILOT1), an ArduPilot
  copter (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA) whose custom mode is ArduCopter's: search AUTO,
  suppress GUIDED, return RTL, hold LOITER, lost (out of battery) LAND; the world is system 251, component 190, a GCS
  (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID), so no ground station takes it for a vehicle;
* per interval and drone (STREAMED, each at its own rate, settable by SET_MESSAGE_INTERVAL): HEARTBEAT,
  GLOBAL_POSITION_INT, LOCAL_POSITION_NED (origin: the base cell), SYS_STATUS, BATTERY_STATUS,
  EXTENDED_SYS_STATE, GPS_RAW_INT, ATTITUDE and, at a low rate, HOME_POSITION; per interval the world's
  HEARTBEAT (and, when asked, a STATUSTEXT with the tick, burning and burned counts);
* STATUSTEXT on a drone's events: fire detected, payload empty, returning, lost, rejoined (a restarted
  agent's drone flies again: it reappears with its next observation);
* commands: MAV_CMD_NAV_RETURN_TO_LAUNCH, and the modes AUTO (search), RTL (return) and LOITER, POSHOLD or
  BRAKE (hold) by MAV_CMD_DO_SET_MODE or SET_MODE, in COMMAND_LONG or COMMAND_INT, to one drone or (target
  system 0) to all; MAV_CMD_COMPONENT_ARM_DISARM answered as a flying autopilot does;
* every frame is numbered when it is made, right before it is sent, by one encoder per (system, component):
  telemetry, events, answers and the world's relayed COMMAND_ACKs alike, so a ground station counts no gap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from protocol import constants as C
from protocol import gcs_services as svc
from protocol import messages
from protocol.codec import Encoder, layout, mavlink

M = mavlink
EARTH_RADIUS_M = 6_371_008.8  # mean Earth radius (IUGG): a local equirectangular map, metre-exact over km
MODE_SEARCH, MODE_SUPPRESS, MODE_RETURN, MODE_LOST, MODE_HOLD = (
    M.EMBER_MODE_SEARCH, M.EMBER_MODE_SUPPRESS, M.EMBER_MODE_RETURN, M.EMBER_MODE_LOST, M.EMBER_MODE_HOLD)
UNKNOWN_U16 = 0xFFFF  # MAVLink's "unknown" of a uint16 field: GPS_RAW_INT's vel and cog ...
UNKNOWN_HEADING = UNKNOWN_U16  # ... and GLOBAL_POSITION_INT's hdg
BROADCAST = 0  # target system 0: every drone
# SYS_STATUS: what a simulated copter has, all present, enabled and healthy (the battery not once it is lost).
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
           | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_SENSOR_BATTERY)
# No fence is present, and none is breached: ArduPilot sets the geofence's health bit whenever its fence has not
# failed, present or not, and MAVProxy reads a clear bit as "fence breach" even with no fence present.
HEALTHY = SENSORS | M.MAV_SYS_STATUS_GEOFENCE
# ArduCopter's flight modes (its custom_mode numbers), which ground stations name for an ArduPilot copter.
COPTER_AUTO, COPTER_GUIDED, COPTER_LOITER, COPTER_RTL, COPTER_LAND, COPTER_POSHOLD, COPTER_BRAKE = 3, 4, 5, 6, 9, 16, 17
# The one table of modes (docs/MAVLINK.md, "Modes"): what each EMBER_MODE reads as in a ground station ...
COPTER_MODE_OF = {MODE_SEARCH: COPTER_AUTO, MODE_SUPPRESS: COPTER_GUIDED, MODE_RETURN: COPTER_RTL,
                  MODE_LOST: COPTER_LAND, MODE_HOLD: COPTER_LOITER}
# ... and the ones a ground station may set, as the world commands (world/commands.py) they are.  Three
# copter modes stop a drone where it is, and clients pick different ones: MAVSDK 3's action.hold() asks for
# LOITER, MAVSDK 4's for BRAKE, a pilot may ask POSHOLD.  A held drone's heartbeat shows the one it was asked.
HOLDS = (COPTER_LOITER, COPTER_POSHOLD, COPTER_BRAKE)
SETTABLE_MODES = {COPTER_AUTO: "search", COPTER_RTL: "return", **dict.fromkeys(HOLDS, "hold")}
MODE_OF_COMMAND = {"return": MODE_RETURN, "search": MODE_SEARCH, "hold": MODE_HOLD}  # a settable mode's
# MAV_CMD_COMPONENT_ARM_DISARM's param1: 1 arms, 0 disarms
ARM, DISARM = 1, 0
COMMAND_TYPES = ("COMMAND_LONG", "COMMAND_INT", "SET_MODE")
COMMANDS = (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_DO_SET_MODE)  # what COMMAND_LONG / COMMAND_INT may ask
# Requests answered here, with COMMAND_ACK ACCEPTED and the message asked for (protocol.gcs_services)
REQUESTS = {M.MAV_CMD_REQUEST_MESSAGE: None,  # param1 names the message (also MESSAGE_INTERVAL's command below)
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
            M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION}
# Telemetry whose rate a ground station may set (MAV_CMD_SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM); the
# heartbeat keeps the bridge's rate, so that a drone is never taken for lost.  What MAVSDK and QGroundControl
# read: EXTENDED_SYS_STATE for in_air, GPS_RAW_INT for the fix, ATTITUDE for the heading, HOME_POSITION for home.
RATED = (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_SYS_STATUS,
         M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_GPS_RAW_INT,
         M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_HOME_POSITION)
TELEMETRY = (M.MAVLINK_MSG_ID_HEARTBEAT, *RATED)  # what a drone sends each interval, in this order
# what MAV_CMD_REQUEST_MESSAGE may ask a drone for: any message it streams, and AUTOPILOT_VERSION
REQUESTABLE = (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, *TELEMETRY)
# The default interval of a message whose default is not the bridge's own rate: the home never moves, so it
# comes once every few seconds, for a client that subscribes late (MAVSDK's home()).
HOME_INTERVAL_S = 5.0
DEFAULT_INTERVALS_S = {M.MAVLINK_MSG_ID_HOME_POSITION: HOME_INTERVAL_S}
_LAYOUTS = {m: layout(m) for m in TELEMETRY}
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
# REQUEST_DATA_STREAM's legacy streams, as the messages above they hold (ArduPilot's grouping: ATTITUDE in
# EXTRA1; the home is not streamed there, so it keeps its own rate)
STREAMS = {M.MAV_DATA_STREAM_ALL: tuple(m for m in RATED if m != M.MAVLINK_MSG_ID_HOME_POSITION),
           M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
           M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_BATTERY_STATUS,
                                               M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_GPS_RAW_INT),
           M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,)}
# GPS_RAW_INT of a simulated receiver: a 3D fix, exact where the drone is; what a receiver reports as good
# (HDOP / VDOP 1.0, in hundredths; 10 satellites) so that no client holds back for a poor fix
GPS_DOP = 100
GPS_SATELLITES = 10
OFF = math.inf  # the interval of a message switched off
INTERVAL_SLACK_S = 0.0005  # a rated message due this much early still goes (the bridge's clock jitters)
# The connect-time services (protocol.gcs_services) a drone answers, by message type
SERVICES = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "MISSION_REQUEST_LIST", "MISSION_COUNT",
            "MISSION_CLEAR_ALL", "FILE_TRANSFER_PROTOCOL", "REQUEST_DATA_STREAM")


def command_name(msg) -> str | None:
    """The world command (world/commands.py) of a COMMAND_LONG, COMMAND_INT or SET_MODE: ``rtl``, ``search``,
    ``return``, ``hold``; else None."""
    if msg.get_type() not in COMMAND_TYPES:
        return None
    if msg.get_type() != "SET_MODE" and int(msg.command) == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return "rtl"
    if msg.get_type() == "SET_MODE" or int(msg.command) == M.MAV_CMD_DO_SET_MODE:
        return SETTABLE_MODES.get(custom_mode(msg))
    return None


def requested_id(msg) -> int | None:
    """The message a request command (REQUESTS) asks for, when the drones send it (REQUESTABLE); else None."""
    want = REQUESTS[int(msg.command)]
    if want is None:  # MAV_CMD_REQUEST_MESSAGE: param1 is the message id
        want = whole_number(msg.param1)
    return want if want in REQUESTABLE else None


def custom_mode(msg) -> int | None:
    """The custom mode a SET_MODE or MAV_CMD_DO_SET_MODE (``param2``) asks for, as an int; None when it is none
    (NaN, inf or a fraction: a float field anyone can fill)."""
    return int(msg.custom_mode) if msg.get_type() == "SET_MODE" else whole_number(msg.param2)


def whole_number(param: float) -> int | None:
    """A command's float parameter as the integer it stands for; None for NaN, inf or a fraction (a float field
    anyone can fill)."""
    p = float(param)
    return int(p) if math.isfinite(p) and p == int(p) else None


def targets(msg, drones) -> list[int]:
    """The drones a command is for: its target system, or every one of ``drones`` for target system 0."""
    target = int(msg.target_system)
    return sorted(drones) if target == BROADCAST else [target]


def mode_names() -> str:
    """The settable modes as a STATUSTEXT names them, within its 50 characters: ``AUTO 3, RTL 6, hold
    5/16/17`` (search, return, hold as LOITER, POSHOLD or BRAKE: docs/MAVLINK.md's table)."""
    return f"AUTO {COPTER_AUTO}, RTL {COPTER_RTL}, hold {'/'.join(map(str, HOLDS))}"


def _cm_s(metres_per_s: np.ndarray) -> np.ndarray:
    """GLOBAL_POSITION_INT's int16 cm/s, rounded half to even as round() does, saturated (a lockstep mission's ticks
    can be milliseconds apart)."""
    return np.clip(np.rint(np.asarray(metres_per_s) * 100), -32767, 32767)


@dataclass(frozen=True)
class GeoOrigin:
    """Cells to the Earth: the base cell (base_x, base_y) is at (base_lat, base_lon); +y north, +x east; a tick
    to seconds, energy to volts."""

    base_lat: float
    base_lon: float
    base_alt_m: float
    cruise_alt_m: float
    cell_size_m: float
    base_x: int
    base_y: int
    tick_s: float  # simulated seconds a tick stands for (speeds in m/s)
    battery_full_v: float  # the battery's voltage at full and at zero energy
    battery_empty_v: float

    def volts(self, energy: int) -> float:
        """The battery voltage of a drone with ``energy`` (ENERGY_QUANTUM steps of C.MAX_ENERGY), linear."""
        return self.battery_empty_v + (self.battery_full_v - self.battery_empty_v) * energy / C.MAX_ENERGY

    def to_ned(self, x: float, y: float) -> tuple[float, float]:
        """(north, east) metres of cell (x, y) from the base cell."""
        return (y - self.base_y) * self.cell_size_m, (x - self.base_x) * self.cell_size_m

    def to_global(self, x, y):
        """(latitude, longitude) in degrees of cell (x, y); of every cell at once for arrays."""
        north, east = self.to_ned(x, y)
        lat = self.base_lat + np.degrees(north / EARTH_RADIUS_M)
        lon = self.base_lon + np.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(self.base_lat))))
        return lat, lon

    def to_cell(self, lat: float, lon: float) -> tuple[float, float]:
        """The inverse of :meth:`to_global`: (x, y) in cells, not rounded."""
        north = math.radians(lat - self.base_lat) * EARTH_RADIUS_M
        east = math.radians(lon - self.base_lon) * EARTH_RADIUS_M * math.cos(math.radians(self.base_lat))
        return self.base_x + east / self.cell_size_m, self.base_y + north / self.cell_size_m


@dataclass
class Vehicle:
    """The latest state of one drone, from its observation frames."""

    id: int
    tick: int
    x: int
    y: int
    mode: int
    payload: int
    energy: int  # ENERGY_QUANTUM steps, 0..MAX_ENERGY
    burning: int  # the 7x7 mask of burning cells around it
    time_ms: int = 0
    vx_east: float = 0.0  # m/s over the last move (cells over ticks x GeoOrigin.tick_s)
    vy_north: float = 0.0
    lost: bool = False
    yaw_rad: float = 0.0  # heading of the last move that went somewhere (0: north, +pi/2: east)
    # A mode a ground station should see: the one a heartbeat has not shown yet and the drone has already left
    # (an RTL from a few cells ends between two heartbeats), shown by the next heartbeat, once.
    unshown: int | None = None
    mode_shown: bool = False  # whether a heartbeat has shown ``mode``


@dataclass
class GroundView:
    """Vehicles and world of one mission as a ground station sees them; counts what it could not use."""

    geo: GeoOrigin
    signing_key: bytes | None = None
    params: tuple[svc.Param, ...] = ()  # every drone's parameters (gcs_services.params_from_config)
    vehicles: dict[int, Vehicle] = field(default_factory=dict)
    status: dict = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)  # ignored input, by reason
    commands: dict[str, int] = field(default_factory=dict)  # ground-station commands, by outcome
    _encoders: dict[int, Encoder] = field(default_factory=dict)
    # STATUSTEXTs of events as (system, severity, text), framed when the next interval is sent (numbered then)
    _pending: list[tuple[int, int, str]] = field(default_factory=list)
    status_text: bool = False  # the world's "tick N: burning B, burned D" STATUSTEXT each interval
    # the copter mode a held drone shows: the hold (HOLDS) it was last asked for
    hold_modes: dict[int, int] = field(default_factory=dict)
    # commands forwarded to the world, until its COMMAND_ACK: (drone, commanded id) -> copter mode asked
    _forwarded: dict[tuple[int, int], int] = field(default_factory=dict)
    # seconds between two of each message that no ground station set a rate for: the bridge's 1 / --rate
    # (0: every interval)
    default_interval_s: float = 0.0
    # (drone, message id) -> seconds between two of them, as a ground station set it (absent: the default)
    rates: dict[tuple[int, int], float] = field(default_factory=dict)
    _next_due: dict[tuple[int, int], float] = field(default_factory=dict)  # by the bridge's clock

    def encoder(self, sysid: int) -> Encoder:
        """Frames of drone ``sysid`` come from its autopilot component, the world's from a GCS component."""
        enc = self._encoders.get(sysid)
        if enc is None:
            comp = C.COMP_WORLD_GCS if sysid == C.SYSID_WORLD else C.COMP_VEHICLE
            enc = self._encoders[sysid] = Encoder(sysid, comp, signing_key=self.signing_key)
        return enc

    def count(self, reason: str) -> None:
        self.counts[reason] = self.counts.get(reason, 0) + 1

    # ----------------------------------------------------------------------------------------- input
    def on_observation(self, msg, time_ms: int, sysid: int | None = None) -> None:
        """A decoded EMBER_OBSERVATION of drone ``sysid`` (None: ``msg.get_srcSystem()``) at world time
        ``time_ms``; ``msg``: the message, or its fields by name (Decoder.decode_fields)."""
        vid = msg.get_srcSystem() if sysid is None else sysid
        if not C.DRONE_ID_MIN <= vid <= C.DRONE_ID_MAX:
            self.count("not_a_drone")
            return
        old = self.vehicles.get(vid)
        new = Vehicle(vid, int(msg.tick), int(msg.x), int(msg.y), int(msg.mode), int(msg.payload), int(msg.energy),
                      int(msg.burning), int(time_ms))
        if old is not None:
            if new.tick < old.tick:
                self.count("stale_observation")
                return
            new.yaw_rad = old.yaw_rad
            if old.lost:  # a restarted agent: the drone flies again, from the base (no velocity from the jump)
                self._say(vid, M.MAV_SEVERITY_NOTICE, f"rejoined at ({new.x},{new.y})")
            else:  # over simulated time, not the world's clock (a lockstep mission ticks as fast as it can)
                dt = (new.tick - old.tick) * self.geo.tick_s
                if dt > 0:
                    new.vx_east = (new.x - old.x) * self.geo.cell_size_m / dt
                    new.vy_north = (new.y - old.y) * self.geo.cell_size_m / dt
                if new.vx_east or new.vy_north:
                    new.yaw_rad = math.atan2(new.vx_east, new.vy_north)
                self._events(old, new)
            self._carry_mode(old, new)
        self.vehicles[vid] = new

    @staticmethod
    def _carry_mode(old: Vehicle, new: Vehicle) -> None:
        """What the heartbeats have shown, carried to a drone's newer state: a mode left before any heartbeat
        showed it is still shown once (at most one such: the view lags the drone by one heartbeat at worst)."""
        if new.mode == old.mode:
            new.unshown, new.mode_shown = old.unshown, old.mode_shown
        else:
            new.unshown = old.unshown if old.unshown is not None else None if old.mode_shown else old.mode
        if new.unshown == new.mode:
            new.unshown = None

    def _events(self, old: Vehicle, new: Vehicle) -> None:
        if new.burning and not old.burning:
            self._say(new.id, M.MAV_SEVERITY_WARNING, f"fire detected near ({new.x},{new.y})")
        if new.payload == 0 and old.payload > 0:
            self._say(new.id, M.MAV_SEVERITY_NOTICE, "payload empty")
        if new.mode == MODE_RETURN and old.mode != MODE_RETURN:
            self._say(new.id, M.MAV_SEVERITY_INFO, "returning to base")
        if new.mode == MODE_HOLD and old.mode != MODE_HOLD:
            self._say(new.id, M.MAV_SEVERITY_INFO, f"holding at ({new.x},{new.y})")
        if new.mode == MODE_LOST and old.mode != MODE_LOST:
            self._say(new.id, M.MAV_SEVERITY_ERROR, "link lost")

    def on_positions(self, tick: int, ids, xy) -> None:
        """The drones' cells after tick ``tick`` (a world snapshot): newer than their last observation, and
        at the mission's end the only report of where they ended."""
        for vid, (x, y) in zip(ids, xy, strict=True):
            v = self.vehicles.get(int(vid))
            if v is not None and tick >= v.tick:
                v.x, v.y = int(x), int(y)

    def on_lost(self, vid: int) -> None:
        """The world dropped drone ``vid`` (its process died or left): it stops sending, once said so."""
        v = self.vehicles.get(vid)
        if v is not None and not v.lost:
            v.lost = True
            self._say(vid, M.MAV_SEVERITY_ERROR, "lost: the world dropped this drone")

    def on_status(self, status: dict) -> None:
        self.status = dict(status)

    def _say(self, sysid: int, severity: int, text: str) -> None:
        self._pending.append((sysid, severity, text[:50]))

    def relay(self, msg) -> bytes | None:
        """A decoded COMMAND_ACK or STATUSTEXT of the world's (world/events), framed anew by the encoder of the
        system it is from, when it is sent: the drones' sequence numbers stay one run.  An ACCEPTED mode
        command is shown by at least one heartbeat, however soon the drone leaves the mode.  Other messages:
        None."""
        sysid, kind = msg.get_srcSystem(), msg.get_type()
        enc = self.encoder(sysid)
        if kind == "STATUSTEXT":
            return messages.statustext_frame(enc, svc.text_field(msg.text), int(msg.severity))
        if kind != "COMMAND_ACK":
            return None
        copter = self._forwarded.pop((sysid, int(msg.command)), None)
        v = self.vehicles.get(sysid)
        if copter is not None and v is not None and int(msg.result) == M.MAV_RESULT_ACCEPTED:
            mode = MODE_OF_COMMAND[SETTABLE_MODES[copter]]  # NAV_RETURN_TO_LAUNCH was kept as COPTER_RTL
            if mode == MODE_HOLD:
                self.hold_modes[sysid] = copter
            if v.mode != mode:
                v.unshown = mode
        return enc.pack_fields(M.MAVLINK_MSG_ID_COMMAND_ACK, int(msg.command), int(msg.result), int(msg.progress),
                               int(msg.result_param2), int(msg.target_system), int(msg.target_component))

    # ------------------------------------------------------------------------------------- commands
    def handle(self, msg, now_ns: int) -> tuple[list[bytes], bool]:
        """A decoded frame from a ground station: (frames to answer it with now, whether to forward it to the
        world).  Commands go to :meth:`command`; the connect-time services (parameters, mission, MAVFTP,
        TIMESYNC at clock ``now_ns``) are answered here by each drone they were for."""
        kind = msg.get_type()
        if kind in COMMAND_TYPES:
            return self.command(msg)
        if kind == "TIMESYNC":  # to every system: each drone answers a request with its clock
            replies = [svc.timesync_frame(self.encoder(v), msg, now_ns) for v in self._live()]
            return [r for r in replies if r is not None], False
        if kind not in SERVICES:
            return [], False  # heartbeats and the like of the ground station itself
        to = self._addressed(msg)
        if to is None:
            return [], False
        out, known = [], True
        for drone in to:
            enc = self.encoder(drone)
            if kind.startswith("PARAM_"):
                frames, known = svc.parameters(enc, self.params, msg)  # unknown: PARAM_ERROR, and counted
            elif kind.startswith("MISSION_"):
                frames = svc.mission(enc, msg)
            elif kind == "REQUEST_DATA_STREAM":  # legacy, and answered by nothing in the protocol
                rate = float(msg.req_message_rate)
                for msgid in STREAMS.get(int(msg.req_stream_id), ()):
                    self.set_interval(drone, msgid, 1.0 / rate if msg.start_stop and rate > 0 else OFF)
                frames = []
            else:
                frames = [svc.ftp_reply_frame(enc, msg)]
            out += frames
        self._counted("answered" if known else "unknown_param")
        return out, False

    def _live(self) -> list[int]:
        return sorted(i for i, v in self.vehicles.items() if not v.lost)

    def _addressed(self, msg) -> list[int] | None:
        """The drones a request is for (target system 0: all), or None (counted) when it names a system the
        mission does not have or a component other than the autopilot."""
        live = self._live()
        to = targets(msg, live)
        if not to or any(t not in live for t in to):
            self._counted("unknown_system")
            return None
        if int(getattr(msg, "target_component", 0)) not in (0, C.COMP_VEHICLE):  # SET_MODE has none
            self._counted("unknown_component")
            return None
        return to

    def command(self, msg) -> tuple[list[bytes], bool]:
        """A decoded COMMAND_LONG, COMMAND_INT or SET_MODE: (frames to answer it with now, whether to forward it
        to the world).  A command for a known drone (or for all, target system 0) that the drones take goes on
        to the world, which applies it at its next tick and answers with each drone's COMMAND_ACK; a request
        for a message (AUTOPILOT_VERSION, HOME_POSITION) is answered here with its ACK and the message; anything
        else is answered here, from each drone it was for (UNSUPPORTED, DENIED with a STATUSTEXT naming why),
        or, for an unknown system, only counted."""
        to = self._addressed(msg)
        if to is None:
            return [], False
        cmd = None if msg.get_type() == "SET_MODE" else int(msg.command)
        if cmd in (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL):
            return self._message_interval(msg, to)
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(msg, to)
        if cmd in REQUESTS and (want := requested_id(msg)) is not None:
            self._counted("answered")  # each drone's ACK, then the message, framed in the order they go out
            return [f for t in to for f in (self.ack(msg, M.MAV_RESULT_ACCEPTED, t), self._requested(t, want))], False
        if cmd is not None and cmd not in COMMANDS:
            self._counted("unsupported")
            return [self.ack(msg, M.MAV_RESULT_UNSUPPORTED, t) for t in to], False
        if command_name(msg) is None:  # a mode that cannot be set
            self._counted("denied")
            mode = custom_mode(msg)
            text = f"mode {'?' if mode is None else mode}: only {mode_names()}"[:50]
            return [f for t in to for f in (self.ack(msg, M.MAV_RESULT_DENIED, t), messages.statustext_frame(
                self.encoder(t), text, M.MAV_SEVERITY_WARNING))], False
        self._counted("forwarded")
        asked = COPTER_RTL if command_name(msg) == "rtl" else custom_mode(msg)
        for t in to:
            self._forwarded[(t, messages.commanded_id(msg))] = asked
        return [], True

    def _arm_disarm(self, msg, to: list[int]) -> tuple[list[bytes], bool]:
        """MAV_CMD_COMPONENT_ARM_DISARM, as an autopilot answers it: a flying drone is armed already (arm:
        ACCEPTED, nothing changes) and may not be disarmed in the air (DENIED, with a STATUSTEXT saying why);
        a lost drone has landed disarmed (disarm: ACCEPTED; arm: DENIED, its battery is empty)."""
        want = whole_number(msg.param1)
        out, denied = [], False
        for t in to:
            flying = self.vehicles[t].mode != MODE_LOST
            if want not in (ARM, DISARM):
                why = f"arm/disarm param1 {msg.param1}: 1 arms, 0 disarms"
            elif (want == ARM) != flying:
                why = "disarm denied: flying (RTL first)" if flying else "arm denied: landed, battery empty"
            else:
                why = None
            out.append(self.ack(msg, M.MAV_RESULT_ACCEPTED if why is None else M.MAV_RESULT_DENIED, t))
            if why is not None:
                out.append(messages.statustext_frame(self.encoder(t), why[:50], M.MAV_SEVERITY_WARNING))
                denied = True
        self._counted("denied" if denied else "answered")
        return out, False

    def _message_interval(self, msg, to: list[int]) -> tuple[list[bytes], bool]:
        """MAV_CMD_SET_MESSAGE_INTERVAL (param2 in us: -1 off, 0 the default) and GET_MESSAGE_INTERVAL, for the
        RATED telemetry: ACCEPTED (and MESSAGE_INTERVAL with the interval now); another message: UNSUPPORTED."""
        msgid, interval_us = whole_number(msg.param1), whole_number(msg.param2)
        setting = int(msg.command) == M.MAV_CMD_SET_MESSAGE_INTERVAL
        if msgid not in RATED or (setting and (interval_us is None or interval_us < -1)):
            self._counted("unsupported")
            return [self.ack(msg, M.MAV_RESULT_UNSUPPORTED, t) for t in to], False
        out = []
        for t in to:
            if setting:
                self.set_interval(t, msgid, OFF if interval_us == -1 else None if interval_us == 0 else
                                  interval_us / 1e6)
            out.append(self.ack(msg, M.MAV_RESULT_ACCEPTED, t))
            if not setting:
                out.append(self.encoder(t).pack(M.MAVLink_message_interval_message(msgid, self.interval_us(t, msgid))))
        self._counted("answered")
        return out, False

    def set_interval(self, drone: int, msgid: int, seconds: float | None) -> None:
        """``drone``'s interval for message ``msgid``: seconds, OFF, or None for the bridge's own rate."""
        if seconds is None:
            self.rates.pop((drone, msgid), None)
        else:
            self.rates[(drone, msgid)] = seconds

    def interval_s(self, drone: int, msgid: int) -> float:
        """Seconds between two of ``drone``'s ``msgid``: as a ground station set it, else the message's default
        (DEFAULT_INTERVALS_S, or the bridge's own rate); OFF when switched off."""
        default = DEFAULT_INTERVALS_S.get(msgid, self.default_interval_s)
        return self.rates.get((drone, msgid), default)

    def interval_us(self, drone: int, msgid: int) -> int:
        """MESSAGE_INTERVAL's value: -1 when off, else the interval in us (the default when none was set)."""
        seconds = self.interval_s(drone, msgid)
        return -1 if seconds == OFF else int(round(seconds * 1e6))

    def fastest_interval_s(self) -> float:
        """The shortest interval a ground station asked for (inf when none): the bridge sends at least that often."""
        return min((r for r in self.rates.values() if r != OFF), default=math.inf)

    def _due(self, sysid: int, msgid: int, now_s: float | None) -> bool:
        """Whether message ``msgid`` of system ``sysid`` goes out in the interval at ``now_s`` (None: every
        message, every interval), at the interval a ground station set for it or else the default.  Each
        message keeps its own schedule, so its mean rate is the one asked for however the intervals fall."""
        if now_s is None:
            return True
        seconds = self.interval_s(sysid, msgid)
        if seconds == OFF:
            return False
        due = self._next_due.get((sysid, msgid), now_s)
        if now_s < due - INTERVAL_SLACK_S:
            return False
        # the next one an interval on; after a stall, an interval from now (no burst to catch up)
        self._next_due[(sysid, msgid)] = due + seconds if due + seconds > now_s else now_s + seconds
        return True

    def _requested(self, drone: int, msgid: int) -> bytes:
        """``drone``'s message ``msgid`` (REQUESTABLE), framed now."""
        enc = self.encoder(drone)
        if msgid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return svc.autopilot_version_frame(enc)
        v = self.vehicles[drone]
        (payload,) = self.telemetry_payloads(msgid, [v], v.time_ms)
        return enc.frame(_LAYOUTS[msgid], payload)

    def _counted(self, outcome: str) -> None:
        self.commands[outcome] = self.commands.get(outcome, 0) + 1

    def ack(self, msg, result: int, drone: int) -> bytes:
        """COMMAND_ACK of ``msg`` from ``drone``, back to the sender."""
        return messages.command_ack_frame(self.encoder(drone), msg, result)

    # ---------------------------------------------------------------------------------------- output
    def interval(self, time_boot_ms: int, now_s: float | None = None) -> list[bytes]:
        """One interval's frames: every live drone's telemetry, the world's heartbeat (and status text, when
        ``status_text``), and the STATUSTEXTs of the events since the last interval, framed in that order, so
        each system's sequence numbers run in the order the frames go out.  With the bridge's clock ``now_s``,
        each message goes at its interval (:meth:`interval_s`); None sends everything.  Only the frames that go
        are built."""
        out = []
        live = [self.vehicles[vid] for vid in sorted(self.vehicles) if not self.vehicles[vid].lost]
        due = {m: [v for v in live if self._due(v.id, m, now_s)] for m in TELEMETRY}
        # each message's payloads for all the vehicles it is due for at once; then framed vehicle by vehicle
        built = {m: dict(zip((v.id for v in vs), self.telemetry_payloads(m, vs, time_boot_ms), strict=True))
                 for m, vs in due.items() if vs}
        self._heartbeats_shown(due[M.MAVLINK_MSG_ID_HEARTBEAT])
        for v in live:
            enc = self.encoder(v.id)
            out += [enc.frame(_LAYOUTS[m], built[m][v.id]) for m in TELEMETRY if v.id in built.get(m, ())]
        if self._due(C.SYSID_WORLD, M.MAVLINK_MSG_ID_HEARTBEAT, now_s):
            world = self.encoder(C.SYSID_WORLD)
            out.append(messages.heartbeat_frame(world))
            if self.status_text and self.status:
                s = self.status
                out.append(messages.statustext_frame(
                    world, f"tick {s.get('tick', 0)}: burning {s.get('burning', 0)}, burned {s.get('burned', 0)}"[:50],
                    M.MAV_SEVERITY_INFO))
        out += [messages.statustext_frame(self.encoder(sysid), text, severity)
                for sysid, severity, text in self._pending]
        self._pending = []
        return out

    def copter_mode(self, v: Vehicle) -> int:
        """The ArduCopter mode ``v``'s next heartbeat shows: a mode it left unshown first, else its own."""
        mode = v.mode if v.unshown is None else v.unshown
        return self.hold_modes.get(v.id, COPTER_LOITER) if mode == MODE_HOLD else COPTER_MODE_OF.get(mode, COPTER_LAND)

    @staticmethod
    def _heartbeats_shown(vs: list[Vehicle]) -> None:
        for v in vs:
            if v.unshown is None:
                v.mode_shown = True
            v.unshown = None

    def telemetry_payloads(self, msgid: int, vs: list[Vehicle], time_boot_ms: int) -> list[bytes]:
        """The payloads of TELEMETRY message ``msgid`` of vehicles ``vs``, built as one numpy record per message
        (the whole swarm's telemetry goes through here each interval)."""
        g, n, lay = self.geo, len(vs), _LAYOUTS[msgid]
        lost = np.array([v.mode == MODE_LOST for v in vs], dtype=bool)
        t = int(time_boot_ms) & 0xFFFFFFFF
        if msgid == M.MAVLINK_MSG_ID_HEARTBEAT:  # an ArduPilot copter, ArduCopter's mode (COPTER_MODE_OF)
            return lay.payloads(
                n, type=M.MAV_TYPE_QUADROTOR, autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                base_mode=np.where(lost, CUSTOM, CUSTOM | M.MAV_MODE_FLAG_SAFETY_ARMED),
                custom_mode=[self.copter_mode(v) for v in vs],
                system_status=np.where(lost, M.MAV_STATE_CRITICAL, M.MAV_STATE_ACTIVE), mavlink_version=3)
        if msgid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:  # flying, or landed where its battery ran out
            return lay.payloads(n, vtol_state=M.MAV_VTOL_STATE_UNDEFINED,
                                landed_state=np.where(lost, M.MAV_LANDED_STATE_ON_GROUND, M.MAV_LANDED_STATE_IN_AIR))
        if msgid == M.MAVLINK_MSG_ID_ATTITUDE:  # level, facing the way it last moved
            return lay.payloads(n, time_boot_ms=t, yaw=[v.yaw_rad for v in vs])
        alt_mm = int(round((g.base_alt_m + g.cruise_alt_m) * 1000))
        if msgid == M.MAVLINK_MSG_ID_HOME_POSITION:  # the base cell, also LOCAL_POSITION_NED's origin
            lat, lon = g.to_global(g.base_x, g.base_y)
            return lay.payloads(n, latitude=int(round(lat * 1e7)), longitude=int(round(lon * 1e7)),
                                altitude=int(round(g.base_alt_m * 1000)), q=[1.0, 0.0, 0.0, 0.0],
                                time_usec=1000 * t)
        if msgid in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                     M.MAVLINK_MSG_ID_GPS_RAW_INT):
            x = np.array([v.x for v in vs], dtype=np.int64)
            y = np.array([v.y for v in vs], dtype=np.int64)
            ve = np.array([v.vx_east for v in vs], dtype=np.float64)
            vn = np.array([v.vy_north for v in vs], dtype=np.float64)
            north, east = g.to_ned(x, y)
            if msgid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                return lay.payloads(n, time_boot_ms=t, x=north, y=east, z=-g.cruise_alt_m, vx=vn, vy=ve)
            lat, lon = g.to_global(x, y)
            moving = (ve != 0) | (vn != 0)
            hdg = np.where(moving, np.rint(np.degrees(np.arctan2(ve, vn)) % 360 * 100) % 36000, UNKNOWN_HEADING)
            if msgid == M.MAVLINK_MSG_ID_GPS_RAW_INT:
                return lay.payloads(
                    n, time_usec=1000 * t, fix_type=M.GPS_FIX_TYPE_3D_FIX, lat=np.rint(lat * 1e7),
                    lon=np.rint(lon * 1e7), alt=alt_mm, eph=GPS_DOP, epv=GPS_DOP,
                    vel=np.minimum(np.rint(np.hypot(ve, vn) * 100), UNKNOWN_U16 - 1),
                    cog=hdg, satellites_visible=GPS_SATELLITES)
            return lay.payloads(
                n, time_boot_ms=t, lat=np.rint(lat * 1e7), lon=np.rint(lon * 1e7), alt=alt_mm,
                relative_alt=int(round(g.cruise_alt_m * 1000)), vx=_cm_s(vn), vy=_cm_s(ve), hdg=hdg)
        energy = np.array([v.energy for v in vs], dtype=np.int64)
        volts_mv = np.rint(1000 * g.volts(energy))
        if msgid == M.MAVLINK_MSG_ID_SYS_STATUS:
            return lay.payloads(
                n, onboard_control_sensors_present=SENSORS, onboard_control_sensors_enabled=SENSORS,
                onboard_control_sensors_health=np.where(lost, HEALTHY & ~M.MAV_SYS_STATUS_SENSOR_BATTERY, HEALTHY),
                voltage_battery=volts_mv, current_battery=-1, battery_remaining=np.rint(100 * energy / C.MAX_ENERGY))
        # BATTERY_STATUS: the whole battery's voltage in cell 0 (as MAVLink asks when cells are not measured), the
        # others unknown
        cells = np.full((n, 10), 0xFFFF, dtype=np.int64)
        cells[:, 0] = np.minimum(volts_mv, 0xFFFE)
        return lay.payloads(
            n, battery_function=M.MAV_BATTERY_FUNCTION_ALL, type=M.MAV_BATTERY_TYPE_LIPO, temperature=0x7FFF,
            voltages=cells, current_battery=-1, current_consumed=-1, energy_consumed=-1,
            battery_remaining=np.rint(energy / 100))
