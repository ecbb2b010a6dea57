"""The world server's membership and frame checks, in-process (no Zenoh session, no processes)."""

from __future__ import annotations

import zenoh
from zenoh_fakes import Query, Sample  # this folder is on sys.path

from core import config
from core.actions import MODE_LOST
from nodes.world import WorldNode
from protocol import constants as C
from protocol import keys, messages
from protocol.codec import Decoder, Encoder
from protocol.observation_codec import encode_action
from world.state import init_state


def _server(drones: int = 3) -> WorldNode:
    cfg = config.load(None, {"world": {"grid": 40, "ticks": 10}, "drones": {"count": drones}})
    return WorldNode(cfg, "heuristic", mission="t", log=lambda m: None)


def _join(srv: WorldNode, requested: int = 0, role: int = 1):
    request = messages.join_request_frame(Encoder(C.SYSID_UNASSIGNED, C.COMP_AGENT), 42, role, requested, "x")
    q = Query(keys.world_join("t"), request)
    srv._on_join(q)
    return Decoder().decode(q.replies[0], expected_sysid=C.SYSID_WORLD)


def test_joins_get_the_lowest_free_ids_then_full():
    srv = _server(3)
    assert [_join(srv).drone_id for _ in range(3)] == [1, 2, 3]
    r = _join(srv)
    assert (r.status, r.drone_id) == (1, 0)  # FULL
    assert _join(srv, requested=2).status == 3  # ID_TAKEN
    assert _join(srv, role=2).status == 0  # a trainer is welcome and flies nothing


def test_a_lost_drone_frees_its_id_and_cell_and_a_rejoin_starts_at_the_base():
    srv = _server(3)
    for _ in range(3):
        _join(srv)
    state = srv.state = init_state(srv.cfg, srv.seed)
    for d in (1, 2, 3):
        srv._on_up(Sample(keys.drone_up("t", d), messages.heartbeat_frame(Encoder(d, C.COMP_AGENT))))
    srv._apply_membership(state)
    srv.started = True
    state.x[1], state.y[1], state.payload[1], state.battery[1] = 20, 20, 0, 0.3
    srv._on_alive(Sample(keys.alive_drone("t", 2), kind=zenoh.SampleKind.DELETE))
    srv._apply_membership(state)
    assert not state.alive[1] and state.mode[1] == MODE_LOST and srv.stats.lost_drones == 1
    assert _join(srv).drone_id == 2
    srv._on_up(Sample(keys.drone_up("t", 2), messages.heartbeat_frame(Encoder(2, C.COMP_AGENT))))
    srv._apply_membership(state)
    assert state.alive[1] and state.payload[1] == srv.cfg.drones.payload and state.battery[1] == 1.0
    assert (state.x[1], state.y[1]) != (20, 20)
    taken = {(int(x), int(y)) for x, y in zip(state.x, state.y, strict=True)}
    assert len(taken) == 3  # no two drones share a cell
    assert srv.stats.rejoins == 1


def test_bad_frames_are_counted_per_reason_and_never_raise():
    srv = _server(2)
    _join(srv)
    srv.current_tick, srv.expected = 4, {1}
    up = keys.drone_up("t", 1)
    srv._on_up(Sample(up, b"\x01garbage"))
    srv._on_up(Sample(up, encode_action(4, 0, 0, 0, Encoder(2, C.COMP_AGENT))))
    srv._on_up(Sample("ember/t/drone/01/up", b""))
    srv._on_up(Sample(keys.drone_up("t", 2), encode_action(4, 0, 0, 0, Encoder(2, C.COMP_AGENT))))
    srv._on_up(Sample(up, encode_action(3, 0, 0, 0, Encoder(1, C.COMP_AGENT))))
    srv._on_up(Sample(up, encode_action(5, 0, 0, 0, Encoder(1, C.COMP_AGENT))))
    srv._on_up(Sample(up, encode_action(4, 2, 1, 7, Encoder(1, C.COMP_AGENT))))
    srv._on_up(Sample(up, encode_action(4, 3, 0, 7, Encoder(1, C.COMP_AGENT))))
    srv._on_join(Query(keys.world_join("t"), b"\xfd\x00"))
    srv._on_join(Query(keys.world_join("t"), None))
    assert srv.actions == {1: (2, True)}
    rej = dict(srv.decoder.rejected) | dict(srv.stats.rejected)
    for reason in ("bad_magic", "sysid_mismatch", "bad_key", "unknown_id", "stale_tick", "future_tick",
                   "duplicate", "truncated"):
        assert rej.get(reason, 0) >= 1, (reason, rej)


def test_a_command_to_system_0_is_applied_to_every_flying_drone_and_acknowledged_by_each():
    """A ground station's broadcast (target system 0), as SET_MODE RTL and COMMAND_INT: each live drone
    returns, answers with its own COMMAND_ACK, and gets its own commands.jsonl line; a dead one is skipped."""
    srv = _server(drones=3)
    state = init_state(srv.cfg, seed=1)
    state.alive[1] = False
    gcs = Encoder(255, 190)
    frames = [gcs.pack(messages.M.MAVLink_set_mode_message(0, 1, 6)),  # SET_MODE RTL (ArduCopter's 6)
              gcs.pack(messages.M.MAVLink_command_int_message(3, 1, 0, messages.M.MAV_CMD_DO_SET_MODE, 0, 0, 1, 3,
                                                              0, 0, 0, 0, 0))]  # AUTO (3) for drone 3
    for f in frames:
        srv._on_command(Sample("ember/t/world/command", f))
    sent = []
    srv._put = lambda pub, data: sent.append(data)
    srv._apply_commands(state, None)
    assert srv.commands == [{"tick": 0, "drone": 1, "command": "return"}, {"tick": 0, "drone": 3, "command": "return"},
                            {"tick": 0, "drone": 3, "command": "search"}]
    acks = [m for m in map(Decoder().decode, sent) if m.get_type() == "COMMAND_ACK"]
    assert [(a.get_srcSystem(), a.command, a.result) for a in acks] == [
        (1, messages.M.MAVLINK_MSG_ID_SET_MODE, messages.M.MAV_RESULT_ACCEPTED),
        (3, messages.M.MAVLINK_MSG_ID_SET_MODE, messages.M.MAV_RESULT_ACCEPTED),
        (3, messages.M.MAV_CMD_DO_SET_MODE, messages.M.MAV_RESULT_ACCEPTED)]
