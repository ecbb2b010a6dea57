"""What a ground station sees while a mission flies (issue 45): one run of sequence numbers per (system,
component) across telemetry, events, answers and the world's relayed ACKs; the vehicle ArduPilot's clients
expect (BRAKE and POSHOLD hold, arm answered, every mode shown); the standard streams at their rates."""

from __future__ import annotations

import math
from collections import Counter

import pytest
from ground_station import GCS_COMPONENT, GCS_SYSTEM, GEO, decode_all, from_gcs, observation
from pymavlink.dialects.v20 import common as mavcommon

from core.config import Config
from protocol import constants as C
from protocol import messages
from protocol.codec import Encoder, mavlink
from protocol.gcs import (
    COPTER_AUTO,
    COPTER_BRAKE,
    COPTER_LOITER,
    COPTER_POSHOLD,
    COPTER_RTL,
    HOME_INTERVAL_S,
    MODE_HOLD,
    MODE_LOST,
    MODE_RETURN,
    MODE_SEARCH,
    TELEMETRY,
    GroundView,
    command_name,
)
from protocol.gcs_services import params_from_config

M = mavcommon
BRIDGE_HZ = 2.0


def _view(drones=(1, 2, 3)) -> GroundView:
    view = GroundView(GEO, default_interval_s=1.0 / BRIDGE_HZ,
                      params=params_from_config(Config().replace(drones={"count": 3}).to_dict()))
    for d in drones:
        view.on_observation(observation(d, 1, 10, 10), 100)
    return view


def _set_mode(target: int, mode: int):
    return from_gcs(mavlink.MAVLink_set_mode_message(target, 1, mode))


def _long(target: int, command: int, p1: float = 0.0, p2: float = 0.0):
    return from_gcs(mavlink.MAVLink_command_long_message(target, 1, command, 0, p1, p2, 0, 0, 0, 0, 0))


def _world_ack(world_enc: Encoder, command, result: int = M.MAV_RESULT_ACCEPTED):
    """The world's COMMAND_ACK of ``command`` from drone ``world_enc.sysid``, numbered by the world's own encoder
    (nodes/world.py), decoded as the bridge receives it from world/events."""
    return mavlink.MAVLink(None).decode(bytearray(messages.command_ack_frame(world_enc, command, result)))


def _heartbeat_modes(frames: list[bytes], drone: int) -> list[int]:
    return [m.custom_mode for m in decode_all(frames) if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == drone]


# ------------------------------------------------------------------------------------ sequence numbers
def test_each_systems_sequence_numbers_run_without_gap_across_telemetry_events_answers_and_acks():
    """Frames in the order the bridge sends them (intervals, answers, relayed world ACKs and texts between them):
    every (system, component) counts up by one, whatever the world's own counters were."""
    view = _view()
    world_encs = {d: Encoder(d, C.COMP_VEHICLE) for d in (1, 2, 3)}
    for enc in world_encs.values():  # the world's counters are elsewhere: its drones sent other frames before
        enc.mav.seq = 200
    sent: list[bytes] = []
    for step in range(40):
        t = 0.25 * step
        d = 1 + step % 3
        # events between intervals: fire seen, payload empty, a return
        view.on_observation(observation(d, 2 + step, 10 + step % 5, 10, mode=MODE_RETURN if step % 7 == 0 else 0,
                                        payload=0 if step % 5 == 0 else 4, burning=step % 2), int(1000 * t))
        if step % 4 == 1:  # requests answered here: a parameter, a message (its ACK goes first), an arm
            sent += view.handle(from_gcs(mavlink.MAVLink_param_request_read_message(d, 1, b"PAYLOAD", -1)), 0)[0]
            sent += view.command(_long(d, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))[0]
            sent += view.command(_long(0, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION))[0]
            sent += view.command(_long(d, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0))[0]  # disarm: DENIED and a text
        if step % 4 == 2:  # a command forwarded, and the world's ACK and denial text relayed
            cmd = _long(d, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
            assert view.command(cmd) == ([], True)
            sent.append(view.relay(_world_ack(world_encs[d], cmd)))
            text = messages.statustext_frame(world_encs[d], "rtl denied: lost", M.MAV_SEVERITY_WARNING)
            sent.append(view.relay(mavlink.MAVLink(None).decode(bytearray(text))))
        sent += view.interval(int(1000 * t), t)
    msgs = decode_all(sent)
    assert len(msgs) == len(sent) > 300
    kinds = {m.get_type() for m in msgs}
    assert {"COMMAND_ACK", "STATUSTEXT", "PARAM_VALUE", "HEARTBEAT", "ATTITUDE", "AUTOPILOT_VERSION"} <= kinds
    by_source: dict[tuple[int, int], list[int]] = {}
    for m in msgs:
        by_source.setdefault((m.get_srcSystem(), m.get_srcComponent()), []).append(m.get_seq())
    assert set(by_source) == {(1, 1), (2, 1), (3, 1), (C.SYSID_WORLD, C.COMP_WORLD_GCS)}
    for source, seqs in by_source.items():
        gaps = [(a, b) for a, b in zip(seqs, seqs[1:], strict=False) if b != (a + 1) % 256]
        assert not gaps, f"{source}: {gaps[:5]}"


def test_a_relayed_ack_keeps_its_fields_and_other_world_messages_are_not_relayed():
    view = _view()
    cmd = _long(2, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    (ack,) = decode_all([view.relay(_world_ack(Encoder(2, C.COMP_VEHICLE), cmd, M.MAV_RESULT_DENIED))])
    assert (ack.get_srcSystem(), ack.command, ack.result, ack.target_system, ack.target_component) == (
        2, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_RESULT_DENIED, GCS_SYSTEM, GCS_COMPONENT)
    drop = messages.fire_detection_frame(Encoder(3, C.COMP_VEHICLE), 3, 1, 1, 1)
    assert view.relay(mavlink.MAVLink(None).decode(bytearray(drop))) is None


# --------------------------------------------------------------------------------------------- modes
@pytest.mark.parametrize("hold", [COPTER_LOITER, COPTER_POSHOLD, COPTER_BRAKE])
def test_every_copter_hold_holds_and_the_heartbeat_shows_the_one_asked(hold):
    view = _view()
    ask = _set_mode(2, hold)
    assert command_name(ask) == "hold" and command_name(_long(2, M.MAV_CMD_DO_SET_MODE, 1, hold)) == "hold"
    assert view.command(ask) == ([], True)
    view.relay(_world_ack(Encoder(2, C.COMP_VEHICLE), ask))
    view.on_observation(observation(2, 5, 10, 10, mode=MODE_HOLD), 500)
    assert _heartbeat_modes(view.interval(500, 0.0), 2) == [hold]
    assert _heartbeat_modes(view.interval(1000, 0.5), 2) == [hold]
    view.on_observation(observation(2, 9, 10, 10, mode=MODE_SEARCH), 900)  # back to search: AUTO
    assert _heartbeat_modes(view.interval(1500, 1.0), 2) == [COPTER_AUTO]


def test_arm_in_flight_is_accepted_and_changes_nothing_and_disarm_is_denied_with_a_reason():
    view = _view()
    frames, forward = view.command(_long(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    (ack,) = decode_all(frames)
    assert not forward and (ack.command, ack.result) == (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_ACCEPTED)
    for force in (0.0, 21196.0):  # a forced disarm too: the drone is flying
        frames, forward = view.command(_long(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, force))
        ack, text = decode_all(frames)
        assert not forward and ack.result == M.MAV_RESULT_DENIED and "flying" in text.text
    view.on_observation(observation(3, 4, 12, 12, mode=MODE_LOST, energy=0), 400)  # landed, battery empty
    ack, text = decode_all(view.command(_long(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))[0])
    assert ack.result == M.MAV_RESULT_DENIED and "battery" in text.text
    (ack,) = decode_all(view.command(_long(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0))[0])
    assert ack.result == M.MAV_RESULT_ACCEPTED
    heartbeats = [m for m in decode_all(view.interval(500)) if m.get_type() == "HEARTBEAT" and m.get_srcSystem() < 4]
    armed = {m.get_srcSystem(): bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) for m in heartbeats}
    assert armed == {1: True, 2: True, 3: False}  # nothing changed
    assert view.commands == {"answered": 2, "denied": 3}


def test_a_mode_left_before_a_heartbeat_is_shown_by_the_next_one():
    view = _view()
    assert _heartbeat_modes(view.interval(0, 0.0), 1) == [COPTER_AUTO]
    # an RTL from a few cells: return and search again between two heartbeats
    view.on_observation(observation(1, 2, 10, 10, mode=MODE_RETURN), 100)
    view.on_observation(observation(1, 3, 9, 9, mode=MODE_SEARCH), 200)
    assert _heartbeat_modes(view.interval(500, 0.5), 1) == [COPTER_RTL]
    assert _heartbeat_modes(view.interval(1000, 1.0), 1) == [COPTER_AUTO]
    assert _heartbeat_modes(view.interval(1500, 1.5), 1) == [COPTER_AUTO]
    # an accepted RTL whose return the bridge never saw in an observation (it reads them once an interval)
    rtl = _long(1, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    assert view.command(rtl) == ([], True)
    view.relay(_world_ack(Encoder(1, C.COMP_VEHICLE), rtl))
    view.on_observation(observation(1, 9, 10, 10, mode=MODE_SEARCH), 900)
    assert _heartbeat_modes(view.interval(2000, 2.0), 1) == [COPTER_RTL]
    assert _heartbeat_modes(view.interval(2500, 2.5), 1) == [COPTER_AUTO]
    # a denied one shows nothing new
    view.command(rtl)
    view.relay(_world_ack(Encoder(1, C.COMP_VEHICLE), rtl, M.MAV_RESULT_DENIED))
    assert _heartbeat_modes(view.interval(3000, 3.0), 1) == [COPTER_AUTO]


# ------------------------------------------------------------------------------------------- streams
def _count(view: GroundView, start: float, seconds: float, drone: int = 1) -> Counter:
    """Messages of ``drone`` over ``seconds`` of the bridge's loop from its clock at ``start``: intervals at its
    period, which follows the fastest rate a ground station asked for (nodes.bridge.BridgeNode._period)."""
    period = min(1.0 / BRIDGE_HZ, max(1.0 / 50, view.fastest_interval_s()))
    got: Counter = Counter()
    for k in range(int(round(seconds / period))):
        now = start + k * period
        got.update(m.get_type() for m in decode_all(view.interval(int(1000 * now), now)) if m.get_srcSystem() == drone)
    return got


STREAMED = ("HEARTBEAT", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "SYS_STATUS", "BATTERY_STATUS",
            "EXTENDED_SYS_STATE", "GPS_RAW_INT", "ATTITUDE", "HOME_POSITION")


def test_each_stream_comes_at_its_default_rate_and_at_the_rate_a_ground_station_sets():
    assert len(STREAMED) == len(TELEMETRY)
    seconds = 60.0
    got = _count(_view(), 0.0, seconds)
    for kind in STREAMED:
        want = seconds / (HOME_INTERVAL_S if kind == "HOME_POSITION" else 1.0 / BRIDGE_HZ)
        assert got[kind] == pytest.approx(want, rel=0.1), kind
    for msgid, hz in ((M.MAVLINK_MSG_ID_ATTITUDE, 10.0), (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0),
                      (M.MAVLINK_MSG_ID_HOME_POSITION, 0.5), (M.MAVLINK_MSG_ID_GPS_RAW_INT, 4.0)):
        view = _view()
        (ack,) = decode_all(view.command(_long(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / hz))[0])
        assert ack.result == M.MAV_RESULT_ACCEPTED
        got = _count(view, 0.0, seconds)
        name = mavcommon.mavlink_map[msgid].msgname
        assert got[name] == pytest.approx(seconds * hz, rel=0.1), name
        assert got["HEARTBEAT"] == pytest.approx(seconds * BRIDGE_HZ, rel=0.1)  # the heartbeat keeps its rate
        view.command(_long(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, -1))  # off
        assert _count(view, seconds, 10.0)[name] == 0
        view.command(_long(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 0))  # the default again
        default = HOME_INTERVAL_S if msgid == M.MAVLINK_MSG_ID_HOME_POSITION else 1.0 / BRIDGE_HZ
        assert _count(view, seconds + 10.0, 30.0)[name] == pytest.approx(30.0 / default, rel=0.1)


def test_the_streams_say_in_air_a_3d_fix_where_it_is_its_heading_and_its_home():
    view = _view(drones=(1, 2))
    view.on_observation(observation(1, 3, 12, 10), 300)  # 2 cells east in 2 ticks
    view.on_observation(observation(2, 3, 10, 10, mode=MODE_LOST, energy=0), 300)
    msgs = decode_all(view.interval(300))
    of = {(m.get_type(), m.get_srcSystem()): m for m in msgs}
    assert of[("EXTENDED_SYS_STATE", 1)].landed_state == M.MAV_LANDED_STATE_IN_AIR
    assert of[("EXTENDED_SYS_STATE", 2)].landed_state == M.MAV_LANDED_STATE_ON_GROUND
    gps, pos = of[("GPS_RAW_INT", 1)], of[("GLOBAL_POSITION_INT", 1)]
    assert gps.fix_type == M.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible > 0
    assert (gps.lat, gps.lon, gps.alt) == (pos.lat, pos.lon, pos.alt)
    assert gps.vel == round(100 * 2 * GEO.cell_size_m / (2 * GEO.tick_s)) and gps.cog == 9000  # east
    assert of[("ATTITUDE", 1)].yaw == pytest.approx(math.pi / 2)
    home = of[("HOME_POSITION", 1)]
    assert GEO.to_cell(home.latitude / 1e7, home.longitude / 1e7) == pytest.approx((GEO.base_x, GEO.base_y), abs=0.02)
    view.on_observation(observation(1, 5, 12, 10), 500)  # hovering: it still faces east, no course over ground
    msgs = decode_all(view.interval(500))
    of = {(m.get_type(), m.get_srcSystem()): m for m in msgs}
    assert of[("ATTITUDE", 1)].yaw == pytest.approx(math.pi / 2) and of[("GPS_RAW_INT", 1)].cog == 0xFFFF


def test_parameters_are_typed_as_ardupilot_types_them():
    view = _view()
    frames, _ = view.handle(from_gcs(mavlink.MAVLink_param_request_list_message(1, 1)), 0)
    values = decode_all(frames)
    assert len(values) == len(view.params) and {v.param_type for v in values} <= {M.MAV_PARAM_TYPE_INT32,
                                                                                   M.MAV_PARAM_TYPE_REAL32}
    flag = next(v for v in values if v.param_id == "RTL_WHEN_EMPTY")
    assert flag.param_type == M.MAV_PARAM_TYPE_INT32 and flag.param_value in (0.0, 1.0)


def test_any_streamed_message_may_be_requested_and_comes_after_its_ack():
    view = _view()
    for msgid in (M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_HOME_POSITION,
                  M.MAVLINK_MSG_ID_AUTOPILOT_VERSION):
        ack, answer = decode_all(view.command(_long(2, M.MAV_CMD_REQUEST_MESSAGE, msgid))[0])
        assert (ack.result, answer.get_msgId(), answer.get_srcSystem()) == (M.MAV_RESULT_ACCEPTED, msgid, 2)
        assert answer.get_seq() == (ack.get_seq() + 1) % 256
    (ack,) = decode_all(view.command(_long(2, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SCALED_IMU))[0])
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
