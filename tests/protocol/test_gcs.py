"""protocol.gcs: what a ground station sees of a mission, and the answers it gets (protocol.gcs_services: what
it asks each drone at connect), decoded with pymavlink's own common dialect."""

from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np
import pytest
from ground_station import GEO  # this folder is on sys.path
from ground_station import decode_all as _decode_all
from ground_station import from_gcs as _from_gcs
from ground_station import observation as _obs
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavcommon
from telemetry_frames import battery_frame, copter_heartbeat_frame

from core.config import Config, DroneConfig
from protocol import constants as C
from protocol.codec import Encoder, mavlink
from protocol.gcs import COPTER_AUTO, COPTER_LOITER, COPTER_RTL, GroundView, command_name
from protocol.gcs_services import FTP_HEADER, PARAMS, SWARM_WIDE, params_from_config


@pytest.mark.parametrize(("x", "y"), [(8, 8), (0, 0), (63, 17), (1000, 4000)])
def test_geo_origin_round_trips_and_puts_the_base_at_its_coordinates(x, y):
    lat, lon = GEO.to_global(x, y)
    back = GEO.to_cell(lat, lon)
    assert back == pytest.approx((x, y), abs=1e-6)
    north, east = GEO.to_ned(x, y)
    assert (north, east) == ((y - 8) * 10.0, (x - 8) * 10.0)
    if (x, y) == (8, 8):
        assert (lat, lon) == (45.65, 25.60)
    # one cell north is 10 m of latitude on a 6371 km sphere
    assert GEO.to_global(x, y + 1)[0] - lat == pytest.approx(math.degrees(10.0 / 6_371_008.8))


def test_each_drone_is_its_own_vehicle_and_the_world_is_system_251():
    view = GroundView(GEO)
    view.on_status({"tick": 5, "burning": 7, "burned": 30})
    for d, (x, y) in {1: (8, 8), 2: (20, 9), 3: (5, 30)}.items():
        view.on_observation(_obs(d, 5, x, y, energy=7500), time_ms=500)
    msgs = _decode_all(view.interval(500))
    hb = {(m.get_srcSystem(), m.get_srcComponent()): m for m in msgs if m.get_type() == "HEARTBEAT"}
    # the world is a ground station on a ground-station component: nothing takes it for an autopilot
    assert set(hb) == {(1, 1), (2, 1), (3, 1), (251, mavcommon.MAV_COMP_ID_MISSIONPLANNER)}
    assert all((hb[(d, 1)].type, hb[(d, 1)].autopilot) == (mavcommon.MAV_TYPE_QUADROTOR,
                                                           mavcommon.MAV_AUTOPILOT_ARDUPILOTMEGA) for d in (1, 2, 3))
    world = hb[(251, mavcommon.MAV_COMP_ID_MISSIONPLANNER)]
    assert (world.type, world.autopilot) == (mavcommon.MAV_TYPE_GCS, mavcommon.MAV_AUTOPILOT_INVALID)
    pos = {m.get_srcSystem(): m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"}
    for d, (x, y) in {1: (8, 8), 2: (20, 9), 3: (5, 30)}.items():
        assert GEO.to_cell(pos[d].lat / 1e7, pos[d].lon / 1e7) == pytest.approx((x, y), abs=0.02)
        assert pos[d].relative_alt == 30_000 and pos[d].alt == 630_000
    local = {m.get_srcSystem(): m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"}
    assert (local[2].x, local[2].y, local[2].z) == pytest.approx((10.0, 120.0, -30.0))
    batt = {m.get_srcSystem(): m.battery_remaining for m in msgs if m.get_type() in ("BATTERY_STATUS", "SYS_STATUS")}
    assert batt == {1: 75, 2: 75, 3: 75}
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT" and m.get_srcSystem() == 251]
    assert texts == []  # the world's tick text only when asked (`emberswarm mavlink --status-text`)
    view.status_text = True
    texts = [m.text for m in _decode_all(view.interval(600)) if m.get_type() == "STATUSTEXT"]
    assert texts == ["tick 5: burning 7, burned 30"]
    # the voltage of the battery model at 75 % (13.2 V empty, 16.8 V full), in SYS_STATUS and BATTERY_STATUS
    status = {m.get_srcSystem(): m for m in msgs if m.get_type() == "SYS_STATUS"}
    volts = {m.get_srcSystem(): m.voltages[0] for m in msgs if m.get_type() == "BATTERY_STATUS"}
    assert {d: s.voltage_battery for d, s in status.items()} == volts == {1: 15900, 2: 15900, 3: 15900}
    # every sensor a copter has is present, enabled and healthy; no geofence present, and none breached (a clear
    # health bit is what MAVProxy prints as "fence breach")
    fence = mavcommon.MAV_SYS_STATUS_GEOFENCE
    for s in status.values():
        present = s.onboard_control_sensors_present
        assert present == s.onboard_control_sensors_enabled == s.onboard_control_sensors_health & ~fence
        assert present & mavcommon.MAV_SYS_STATUS_SENSOR_GPS
        assert not s.onboard_control_sensors_present & fence and s.onboard_control_sensors_health & fence


@pytest.mark.parametrize("time_ms", [(100, 200), (100, 101), (100, 100_000)])
def test_speeds_are_cells_over_simulated_time_whatever_the_worlds_clock(time_ms):
    """One cell east and one north in one tick of 0.5 s on 10 m cells: 20 m/s each way, at any tick rate (a
    lockstep mission read 100 m/s before: issue 26)."""
    view = GroundView(GEO)
    view.on_observation(_obs(5, 7, 10, 10), time_ms[0])
    view.on_observation(_obs(5, 8, 11, 11), time_ms[1])
    msgs = _decode_all(view.interval(time_ms[1]))
    (pos,) = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    (ned,) = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert (pos.vx, pos.vy) == (2000, 2000) and (ned.vx, ned.vy) == pytest.approx((20.0, 20.0))
    assert pos.hdg == 4500  # north-east


def test_events_become_status_texts_once_and_a_lost_drone_goes_quiet():
    view = GroundView(GEO)
    view.on_observation(_obs(4, 1, 10, 10, payload=1), 100)
    view.on_observation(_obs(4, 2, 11, 10, payload=0, mode=2, burning=1 << 24), 200)
    view.on_observation(_obs(4, 3, 10, 10, payload=0, mode=2, burning=1 << 24), 300)  # nothing new
    msgs = _decode_all(view.interval(300))
    texts = sorted(m.text for m in msgs if m.get_type() == "STATUSTEXT" and m.get_srcSystem() == 4)
    assert texts == ["fire detected near (11,10)", "payload empty", "returning to base"]
    view.on_lost(4)
    msgs = _decode_all(view.interval(400))
    assert not [m for m in msgs if m.get_srcSystem() == 4 and m.get_type() != "STATUSTEXT"]
    assert [m.text for m in msgs if m.get_srcSystem() == 4] == ["lost: the world dropped this drone"]
    assert view.interval(500) and not [m for m in _decode_all(view.interval(600)) if m.get_srcSystem() == 4]
    # its agent restarted: the drone flies again from the base, says so once, and has no velocity from the jump
    view.on_observation(_obs(4, 9, 0, 0, payload=10), 900)
    msgs = _decode_all(view.interval(900))
    assert [m.text for m in msgs if m.get_srcSystem() == 4 and m.get_type() == "STATUSTEXT"] == ["rejoined at (0,0)"]
    assert [m.get_type() for m in msgs if m.get_srcSystem() == 4].count("HEARTBEAT") == 1
    (ned,) = [m for m in msgs if m.get_srcSystem() == 4 and m.get_type() == "LOCAL_POSITION_NED"]
    assert ned.vx == ned.vy == 0.0
    assert not [m for m in _decode_all(view.interval(1000)) if m.get_type() == "STATUSTEXT" and
                m.get_srcSystem() == 4]


@pytest.mark.parametrize(("mode", "name"), [(0, "AUTO"), (1, "GUIDED"), (2, "RTL"), (3, "LAND")])
def test_a_ground_station_names_each_mode_as_an_arducopter_mode(mode, name):
    """pymavlink (MAVProxy's mode names) reads each drone's heartbeat as ArduCopter's mode of the same meaning."""
    view = GroundView(GEO)
    view.on_observation(_obs(2, 5, 8, 8, mode=mode), time_ms=500)
    (hb,) = [m for m in _decode_all(view.interval(500)) if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2]
    assert mavutil.mode_string_v10(hb) == name
    assert bool(hb.base_mode & mavcommon.MAV_MODE_FLAG_SAFETY_ARMED) == (name != "LAND")  # lost: out of battery


def _command(target: int, command: int, param2: float = 0.0, comp: int = 1, kind: str = "long"):
    gcs = Encoder(255, 190)
    if kind == "int":
        msg = mavlink.MAVLink_command_int_message(target, comp, 0, command, 0, 0, 1.0, param2, 0, 0, 0, 0, 0)
    else:
        msg = mavlink.MAVLink_command_long_message(target, comp, command, 0, 1.0, param2, 0, 0, 0, 0, 0)
    return mavlink.MAVLink(None).decode(bytearray(gcs.pack(msg)))


def _set_mode(target: int, mode: int):
    frame = Encoder(255, 190).pack(mavlink.MAVLink_set_mode_message(target, 1, mode))
    return mavlink.MAVLink(None).decode(bytearray(frame))


def test_commands_are_forwarded_answered_or_counted():
    view = GroundView(GEO)
    view.on_observation(_obs(3, 1, 10, 10), 100)
    assert view.command(_command(3, mavcommon.MAV_CMD_NAV_RETURN_TO_LAUNCH)) == ([], True)
    assert command_name(_command(3, mavcommon.MAV_CMD_NAV_RETURN_TO_LAUNCH)) == "rtl"
    assert command_name(_command(3, mavcommon.MAV_CMD_DO_SET_MODE, COPTER_AUTO)) == "search"
    assert command_name(_command(3, mavcommon.MAV_CMD_DO_SET_MODE, COPTER_RTL)) == "return"
    assert command_name(_command(3, mavcommon.MAV_CMD_DO_SET_MODE, COPTER_LOITER)) == "hold"  # MAVSDK hold()
    assert view.command(_command(3, mavcommon.MAV_CMD_DO_SET_MODE, COPTER_AUTO, comp=0)) == ([], True)  # comp. 0: all
    # a system the mission does not have: no effect, no answer, counted
    assert view.command(_command(9, mavcommon.MAV_CMD_NAV_RETURN_TO_LAUNCH)) == ([], False)
    # not a command the drones take: UNSUPPORTED, from the drone, to the sender
    frames, fwd = view.command(_command(3, mavcommon.MAV_CMD_NAV_TAKEOFF))
    (ack,) = _decode_all(frames)
    assert not fwd and ack.get_type() == "COMMAND_ACK" and ack.result == mavcommon.MAV_RESULT_UNSUPPORTED
    assert (ack.get_srcSystem(), ack.target_system, ack.target_component) == (3, 255, 190)
    # a custom mode that cannot be set (ArduCopter's ALT_HOLD, our old number for return): DENIED, with the reason
    frames, fwd = view.command(_command(3, mavcommon.MAV_CMD_DO_SET_MODE, 2))
    ack, text = _decode_all(frames)
    assert not fwd and ack.result == mavcommon.MAV_RESULT_DENIED and "only AUTO 3, RTL 6, hold 5/16/17" in text.text
    for junk in (float("nan"), float("inf"), 2.5):  # a float field anyone can fill: never a crash
        frames, fwd = view.command(_command(3, mavcommon.MAV_CMD_DO_SET_MODE, junk))
        assert not fwd and _decode_all(frames)[0].result == mavcommon.MAV_RESULT_DENIED
        assert command_name(_command(3, mavcommon.MAV_CMD_DO_SET_MODE, junk)) is None
    assert view.command(_command(3, mavcommon.MAV_CMD_NAV_RETURN_TO_LAUNCH, comp=42)) == ([], False)
    assert view.commands == {"forwarded": 2, "unknown_system": 1, "unsupported": 1, "denied": 4,
                             "unknown_component": 1}


def test_set_mode_command_int_and_the_whole_swarm():
    """What MAVProxy's `mode RTL`, MAVSDK and QGroundControl send: SET_MODE and COMMAND_INT as well as
    COMMAND_LONG, and target system 0 for every drone; refusals are answered by every drone they were for."""
    view = GroundView(GEO)
    for d in (1, 2, 3):
        view.on_observation(_obs(d, 1, 10, 10), 100)
    assert command_name(_set_mode(3, COPTER_RTL)) == "return" and command_name(_set_mode(3, COPTER_AUTO)) == "search"
    assert view.command(_set_mode(3, COPTER_RTL)) == ([], True)
    assert command_name(_command(3, mavcommon.MAV_CMD_NAV_RETURN_TO_LAUNCH, kind="int")) == "rtl"
    assert view.command(_command(0, mavcommon.MAV_CMD_NAV_RETURN_TO_LAUNCH, kind="int")) == ([], True)
    frames, fwd = view.command(_set_mode(0, 2))  # ALT_HOLD for all: each drone says no
    msgs = _decode_all(frames)
    acks = [m for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert not fwd and [a.get_srcSystem() for a in acks] == [1, 2, 3]
    assert {(a.command, a.result) for a in acks} == {(mavcommon.MAVLINK_MSG_ID_SET_MODE, mavcommon.MAV_RESULT_DENIED)}
    view.on_lost(2)
    assert view.command(_set_mode(2, COPTER_RTL)) == ([], False)  # a lost drone is no longer a system here
    assert view.commands == {"forwarded": 2, "denied": 1, "unknown_system": 1}


# ------------------------------------------------------------ connect-time services (protocol.gcs_services)

CFG = Config().replace(drones={"count": 3, "payload": 12, "return_battery": 0.3})


def _view(default_interval_s: float = 0.0) -> GroundView:
    view = GroundView(GEO, params=params_from_config(CFG.to_dict()), default_interval_s=default_interval_s)
    for d in (1, 2, 3):
        view.on_observation(_obs(d, 1, 10, 10), 100)
    return view


def test_every_per_drone_setting_is_a_parameter_with_a_name_a_ground_station_can_hold():
    per_drone = {f.name for f in dataclasses.fields(DroneConfig)} - set(SWARM_WIDE)
    assert set(PARAMS.values()) == per_drone
    assert all(len(name) <= 16 for name in PARAMS)  # MAVLink's param_id


def test_the_parameter_list_arrives_whole_each_index_once_with_the_configs_values():
    view = _view()
    frames, forward = view.handle(_from_gcs(mavlink.MAVLink_param_request_list_message(2, 1)), 0)
    values = _decode_all(frames)
    assert not forward and {m.get_srcSystem() for m in values} == {2}
    assert sorted(m.param_index for m in values) == list(range(len(PARAMS)))
    assert {m.param_count for m in values} == {len(PARAMS)}
    got = {m.param_id: m.param_value for m in values}
    assert got["PAYLOAD"] == 12 and got["RTL_BATTERY"] == pytest.approx(0.3)
    assert {m.param_id: m.param_type for m in values}["PAYLOAD"] == mavcommon.MAV_PARAM_TYPE_INT32


def test_read_by_name_or_index_and_a_set_answers_the_value_as_it_stays():
    view = _view()
    (by_name,) = _decode_all(view.handle(_from_gcs(mavlink.MAVLink_param_request_read_message(
        3, 1, b"RTL_BATTERY", -1)), 0)[0])
    (by_index,) = _decode_all(view.handle(_from_gcs(mavlink.MAVLink_param_request_read_message(
        3, 1, b"", by_name.param_index)), 0)[0])
    assert by_name.param_id == by_index.param_id == "RTL_BATTERY"
    (after_set,) = _decode_all(view.handle(_from_gcs(mavlink.MAVLink_param_set_message(
        3, 1, b"PAYLOAD", 99.0, mavcommon.MAV_PARAM_TYPE_INT32)), 0)[0])
    assert (after_set.param_id, after_set.param_value) == ("PAYLOAD", 12.0)  # read-only: unchanged
    # an unknown name or index: PARAM_ERROR DOES_NOT_EXIST, the request's name and index echoed (ArduPilot's)
    for name, index in ((b"NOPE", -1), (b"", len(PARAMS))):
        frames, fwd = view.handle(_from_gcs(mavlink.MAVLink_param_request_read_message(3, 1, name, index)), 0)
        (err,) = _decode_all(frames)
        assert not fwd and err.get_type() == "PARAM_ERROR" and err.error == mavcommon.MAV_PARAM_ERROR_DOES_NOT_EXIST
        assert (err.param_id, err.param_index, err.target_system, err.get_srcSystem()) == (name.decode(), index, 255, 3)
    (err,) = _decode_all(view.handle(_from_gcs(mavlink.MAVLink_param_set_message(
        3, 1, b"NOPE", 1.0, mavcommon.MAV_PARAM_TYPE_REAL32)), 0)[0])
    assert err.get_type() == "PARAM_ERROR" and err.param_id == "NOPE"
    assert view.commands == {"answered": 3, "unknown_param": 3}


def test_the_mission_is_empty_and_an_upload_is_refused():
    view = _view()
    (count,) = _decode_all(view.handle(_from_gcs(mavlink.MAVLink_mission_request_list_message(1, 1, 0)), 0)[0])
    assert (count.get_type(), count.count, count.target_system, count.target_component) == ("MISSION_COUNT", 0, 255,
                                                                                           190)
    (ack,) = _decode_all(view.handle(_from_gcs(mavlink.MAVLink_mission_count_message(1, 1, 4, 0)), 0)[0])
    assert (ack.get_type(), ack.type) == ("MISSION_ACK", mavcommon.MAV_MISSION_UNSUPPORTED)


def _request(target: int, command: int, param1: float = 0.0):
    return _from_gcs(mavlink.MAVLink_command_long_message(target, 1, command, 0, param1, 0, 0, 0, 0, 0, 0))


def test_autopilot_version_and_home_position_come_with_their_ack():
    view = _view()
    ack, version = _decode_all(view.handle(_request(2, mavcommon.MAV_CMD_REQUEST_MESSAGE,
                                                    mavcommon.MAVLINK_MSG_ID_AUTOPILOT_VERSION), 0)[0])
    assert (ack.result, version.get_type(), version.uid) == (mavcommon.MAV_RESULT_ACCEPTED, "AUTOPILOT_VERSION", 2)
    assert version.capabilities & mavcommon.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    ack, home = _decode_all(view.handle(_request(2, mavcommon.MAV_CMD_GET_HOME_POSITION), 0)[0])
    assert ack.result == mavcommon.MAV_RESULT_ACCEPTED and home.get_type() == "HOME_POSITION"
    lat, lon = GEO.to_global(GEO.base_x, GEO.base_y)
    assert (home.latitude, home.longitude, home.altitude) == (round(lat * 1e7), round(lon * 1e7), 600_000)
    (no,) = _decode_all(view.handle(_request(2, mavcommon.MAV_CMD_REQUEST_MESSAGE, 9999), 0)[0])
    assert no.result == mavcommon.MAV_RESULT_UNSUPPORTED
    # the whole swarm asked at once: each drone answers for itself
    frames, _ = view.handle(_request(0, mavcommon.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES), 0)
    assert [m.uid for m in _decode_all(frames) if m.get_type() == "AUTOPILOT_VERSION"] == [1, 2, 3]


def test_timesync_requests_are_answered_by_every_drone_and_answers_are_not():
    view = _view()
    replies = _decode_all(view.handle(_from_gcs(mavlink.MAVLink_timesync_message(0, 777)), 123_456)[0])
    assert [(m.get_srcSystem(), m.tc1, m.ts1) for m in replies] == [(d, 123_456, 777) for d in (1, 2, 3)]
    assert view.handle(_from_gcs(mavlink.MAVLink_timesync_message(5, 777)), 123_456) == ([], False)


@pytest.mark.parametrize(("opcode", "reply"), [(mavcommon.MAV_FTP_OPCODE_LISTDIRECTORY, mavcommon.MAV_FTP_OPCODE_NAK),
                                               (mavcommon.MAV_FTP_OPCODE_OPENFILERO, mavcommon.MAV_FTP_OPCODE_NAK),
                                               (mavcommon.MAV_FTP_OPCODE_RESETSESSION, mavcommon.MAV_FTP_OPCODE_ACK)])
def test_mavftp_gets_a_nak_instead_of_silence(opcode, reply):
    view = _view()
    payload = FTP_HEADER.pack(41, 0, opcode, 9, 0, 0, 0, 0) + b"@PARAM/p\0"
    req = _from_gcs(mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload.ljust(251, b"\0"))))
    (ans,) = _decode_all(view.handle(req, 0)[0])
    seq, _, op, size, req_op = struct.unpack_from("<HBBBB", bytes(ans.payload))
    assert (ans.target_system, seq, op, req_op) == (255, 42, reply, opcode)
    if reply == mavcommon.MAV_FTP_OPCODE_NAK:
        assert size == 1 and ans.payload[FTP_HEADER.size] == mavcommon.MAV_FTP_ERR_UNKNOWNCOMMAND


def _interval_types(view: GroundView, now_s: float, drone: int = 1) -> list[str]:
    return [m.get_type() for m in _decode_all(view.interval(100, now_s)) if m.get_srcSystem() == drone]


def test_set_message_interval_changes_that_messages_rate_and_get_reads_it_back():
    view = _view(default_interval_s=0.5)  # the bridge at 2 Hz
    set_gpi = _from_gcs(mavlink.MAVLink_command_long_message(1, 1, mavcommon.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                             mavcommon.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 2e6, 0, 0,
                                                             0, 0, 0))  # every 2 s
    (ack,) = _decode_all(view.handle(set_gpi, 0)[0])
    assert ack.result == mavcommon.MAV_RESULT_ACCEPTED and view.fastest_interval_s() == 2.0
    sent = [("GLOBAL_POSITION_INT" in (ts := _interval_types(view, t)), "HEARTBEAT" in ts)
            for t in (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)]
    assert [g for g, _ in sent] == [True, False, False, False, True, False, False, False, True]
    assert all(h for _, h in sent)  # the heartbeat keeps the bridge's rate (every 0.5 s here)
    get = _from_gcs(mavlink.MAVLink_command_long_message(1, 1, mavcommon.MAV_CMD_GET_MESSAGE_INTERVAL, 0,
                                                         mavcommon.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0, 0, 0, 0, 0,
                                                         0))
    ack, interval = _decode_all(view.handle(get, 0)[0])
    assert (interval.message_id, interval.interval_us) == (mavcommon.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 2_000_000)
    get_ned = _from_gcs(mavlink.MAVLink_command_long_message(1, 1, mavcommon.MAV_CMD_GET_MESSAGE_INTERVAL, 0,
                                                             mavcommon.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0, 0, 0, 0,
                                                             0, 0))
    assert _decode_all(view.handle(get_ned, 0)[0])[1].interval_us == 500_000  # not set: the bridge's own rate
    off = _from_gcs(mavlink.MAVLink_command_long_message(0, 1, mavcommon.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                         mavcommon.MAVLINK_MSG_ID_SYS_STATUS, -1, 0, 0, 0, 0, 0))
    assert len(_decode_all(view.handle(off, 0)[0])) == 3  # every drone ACKs
    assert not any("SYS_STATUS" in _interval_types(view, t, d) for t in (5.0, 6.0) for d in (1, 2, 3))
    # the bridge's last interval (its clock at inf) sends what is on, however recently it went, and not what is off
    assert [("SYS_STATUS" in (ts := _interval_types(view, math.inf)), "GLOBAL_POSITION_INT" in ts)] == [(False, True)]
    # a message the drones do not stream: UNSUPPORTED
    other = _from_gcs(mavlink.MAVLink_command_long_message(1, 1, mavcommon.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                           mavcommon.MAVLINK_MSG_ID_SCALED_IMU, 1e5, 0, 0, 0, 0, 0))
    assert _decode_all(view.handle(other, 0)[0])[0].result == mavcommon.MAV_RESULT_UNSUPPORTED


def test_request_data_stream_sets_the_rate_of_its_stream():
    view = _view(default_interval_s=0.5)
    req = _from_gcs(mavlink.MAVLink_request_data_stream_message(2, 1, mavcommon.MAV_DATA_STREAM_POSITION, 10, 1))
    assert view.handle(req, 0) == ([], False)  # the protocol answers it with the stream itself
    assert view.fastest_interval_s() == pytest.approx(0.1)
    got = [_interval_types(view, t, 2).count("LOCAL_POSITION_NED") for t in np.arange(0.0, 1.0, 0.1)]
    assert got == [1] * 10  # 10 Hz, while the heartbeat stays at the bridge's 2 Hz
    assert sum(_interval_types(view, t, 2).count("HEARTBEAT") for t in np.arange(1.0, 2.0, 0.1)) == 2
    stop = _from_gcs(mavlink.MAVLink_request_data_stream_message(2, 1, mavcommon.MAV_DATA_STREAM_POSITION, 0, 0))
    view.handle(stop, 0)
    assert "GLOBAL_POSITION_INT" not in _interval_types(view, 3.0, 2)


def _telemetry_one_by_one(view: GroundView, v, time_boot_ms: int) -> list[bytes]:
    """The code the batched interval replaced, kept as its reference: each of a vehicle's frames packed on
    its own from pymavlink's field order (Encoder.pack_fields, messages.*), with Python's own math."""
    from protocol.gcs import COPTER_LAND, COPTER_MODE_OF, HEALTHY, MODE_LOST, SENSORS, UNKNOWN_HEADING

    M, g = mavlink, view.geo
    enc = Encoder(v.id, C.COMP_VEHICLE)
    t = int(time_boot_ms) & 0xFFFFFFFF
    battery = int(round(100 * v.energy / C.MAX_ENERGY))
    volts_mv = int(round(1000 * (g.battery_empty_v + (g.battery_full_v - g.battery_empty_v) * v.energy
                                 / C.MAX_ENERGY)))
    north, east = (v.y - g.base_y) * g.cell_size_m, (v.x - g.base_x) * g.cell_size_m
    lat = g.base_lat + math.degrees(north / 6_371_008.8)
    lon = g.base_lon + math.degrees(east / (6_371_008.8 * math.cos(math.radians(g.base_lat))))
    speed = math.hypot(v.vx_east, v.vy_north)
    hdg = int(round(math.degrees(math.atan2(v.vx_east, v.vy_north)) % 360 * 100)) % 36000 if speed else \
        UNKNOWN_HEADING

    def cm_s(m: float) -> int:
        return max(-32767, min(32767, int(round(m * 100))))

    return [
        copter_heartbeat_frame(enc, COPTER_MODE_OF.get(v.mode, COPTER_LAND), v.mode != MODE_LOST,
                                        M.MAV_STATE_CRITICAL if v.mode == MODE_LOST else M.MAV_STATE_ACTIVE),
        enc.pack_fields(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, t, int(round(lat * 1e7)), int(round(lon * 1e7)),
                        int(round((g.base_alt_m + g.cruise_alt_m) * 1000)), int(round(g.cruise_alt_m * 1000)),
                        cm_s(v.vy_north), cm_s(v.vx_east), 0, hdg),
        enc.pack_fields(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, t, north, east, -g.cruise_alt_m, v.vy_north, v.vx_east,
                        0.0),
        enc.pack_fields(M.MAVLINK_MSG_ID_SYS_STATUS, SENSORS, SENSORS,
                        HEALTHY if v.mode != MODE_LOST else HEALTHY & ~M.MAV_SYS_STATUS_SENSOR_BATTERY, 0, volts_mv,
                        -1, battery, 0, 0, 0, 0, 0, 0),
        battery_frame(enc, v.energy, volts_mv),
        enc.pack_fields(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 0,
                        M.MAV_LANDED_STATE_ON_GROUND if v.mode == MODE_LOST else M.MAV_LANDED_STATE_IN_AIR),
        enc.pack_fields(M.MAVLINK_MSG_ID_GPS_RAW_INT, 1000 * t, M.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)),
                        int(round(lon * 1e7)), int(round((g.base_alt_m + g.cruise_alt_m) * 1000)), 100, 100,
                        min(int(round(speed * 100)), 0xFFFE), hdg if speed else 0xFFFF, 10, 0, 0, 0, 0, 0, 0),
        enc.pack_fields(M.MAVLINK_MSG_ID_ATTITUDE, t, 0.0, 0.0, v.yaw_rad, 0.0, 0.0, 0.0),
        enc.pack_fields(M.MAVLINK_MSG_ID_HOME_POSITION, int(round(g.base_lat * 1e7)), int(round(g.base_lon * 1e7)),
                        int(round(g.base_alt_m * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 1000 * t),
    ]


def test_the_batched_telemetry_is_the_frame_by_frame_one_byte_for_byte():
    """A swarm of every mode, battery level, cell and speed: GroundView.interval packs each message for all the
    vehicles at once; each frame equals the one packed on its own (the reference above)."""
    from protocol.gcs import Vehicle

    rng = np.random.default_rng(4)
    vehicles = {}
    for vid in range(1, 251):
        speed = [0.0, 0.5, -3.25, 1e-9, 400.0, -400.0, 2.675, -2.665][vid % 8]  # saturating, halves, tiny
        vehicles[vid] = Vehicle(
            vid, 7, int(rng.integers(0, 4096)), int(rng.integers(0, 4096)), int(rng.integers(0, C.MAX_MODE + 1)),
            int(rng.integers(0, 41)), int(rng.choice([0, 1, 50, 150, 9999, 10000, int(rng.integers(0, 10001))])), 0,
            vx_east=speed * rng.choice([0.0, 1.0, -1.0]), vy_north=float(rng.normal() * 3) if vid % 3 else 0.0,
            yaw_rad=float(rng.uniform(-math.pi, math.pi)))
    assert {v.mode for v in vehicles.values()} == set(range(C.MAX_MODE + 1))
    for t in (0, 123_456, 2**32 + 5):
        view = GroundView(GEO, vehicles=dict(vehicles))  # fresh encoders: sequence numbers from 0, as below
        got = view.interval(t)[:-1]  # the drones' telemetry, then the world's heartbeat
        want = [f for vid in sorted(vehicles) for f in _telemetry_one_by_one(view, vehicles[vid], t)]
        assert len(got) == len(want) == 9 * 250
        assert got == want
