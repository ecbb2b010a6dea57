from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import constants as C
from protocol.codec import Decoder, Encoder, ProtocolError, check_frame, decode, layout, mavlink

M = mavlink
u8 = st.integers(0, 255)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
u64 = st.integers(0, 2**64 - 1)
drone_ids = st.integers(C.DRONE_ID_MIN, C.DRONE_ID_MAX)
masks = st.integers(0, 2**49 - 1)
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


@st.composite
def observations(draw):
    grid = draw(st.integers(C.GRID_MIN, C.GRID_MAX))
    return M.MAVLink_ember_observation_message(
        draw(u32), draw(st.integers(0, grid - 1)), draw(st.integers(0, grid - 1)), grid,
        draw(st.lists(u16, min_size=25, max_size=25)), draw(st.lists(u16, min_size=25, max_size=25)),
        draw(masks), draw(masks), draw(masks) & ~(1 << 24), draw(u8), draw(st.integers(0, C.MAX_ENERGY)), draw(u8),
        draw(st.integers(0, 3)), draw(f32), draw(st.lists(st.integers(0, 225), min_size=8, max_size=8)))


@st.composite
def fire_detections(draw):
    r = draw(st.integers(1, 3))
    bits = 0
    for row in range(3 - r, 4 + r):
        for col in range(3 - r, 4 + r):
            if draw(st.booleans()):
                bits |= 1 << (row * 7 + col)
    return M.MAVLink_ember_fire_detection_message(draw(u32), draw(st.integers(0, 4095)), draw(st.integers(0, 4095)),
                                                  bits, r)


def _join_reply(draw):
    status = draw(st.integers(0, 4))
    return M.MAVLink_ember_join_reply_message(draw(u64), draw(u32), draw(u16), draw(u16),
                                              draw(drone_ids) if status == 0 else 0, status, draw(u8))


drone_messages = st.one_of(
    observations(),
    st.builds(M.MAVLink_ember_action_message, u32, st.integers(0, 8), st.integers(0, 1), u32),
    fire_detections(),
    st.builds(M.MAVLink_ember_payload_drop_message, u32, st.integers(0, 4095), st.integers(0, 4095),
              st.integers(0, 3), u8, u16),
)
world_messages = st.one_of(
    st.composite(_join_reply)(),
    st.builds(M.MAVLink_ember_tick_message, u32, u32, u32, u8, st.integers(0, 3)),
)
join_requests = st.builds(M.MAVLink_ember_join_request_message, u64, u16, st.integers(0, 250), st.integers(1, 3),
                          st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=16).map(str.encode))


def _roundtrip(msg, sysid, compid=1):
    enc = Encoder(sysid, compid)
    frame = enc.pack(msg)
    for dec in (Decoder(), Decoder(reference=True)):
        got = dec.decode(frame, expected_sysid=sysid, expected_compid=compid)
        assert got.get_type() == msg.get_type()
        assert got.to_dict() == msg.to_dict()
    # the fast framing gives byte-identical frames
    same = Encoder(sysid, compid).frame(layout(msg.get_msgId()), _payload_of(msg))
    assert same == frame
    return frame


def _payload_of(msg) -> bytes:
    lay = layout(msg.get_msgId())
    vals = []
    for i in lay.wire_order:
        name = msg.fieldnames[i]
        v = getattr(msg, f"_{name}_raw", getattr(msg, name))
        vals.extend(v) if isinstance(v, list) else vals.append(v)
    return lay.struct.pack(*vals)


@settings(max_examples=300, deadline=None)
@given(drone_messages, drone_ids)
def test_roundtrip_drone_messages(msg, sysid):
    _roundtrip(msg, sysid)


@settings(max_examples=100, deadline=None)
@given(world_messages)
def test_roundtrip_world_messages(msg):
    _roundtrip(msg, C.SYSID_WORLD)


@settings(max_examples=100, deadline=None)
@given(join_requests, st.integers(1, 255))
def test_roundtrip_join_request(msg, sysid):
    _roundtrip(msg, sysid)


@pytest.mark.parametrize("msg, sysid", [
    (M.MAVLink_ember_action_message(1, 9, 0, 0), 3),
    (M.MAVLink_ember_action_message(1, 0, 2, 0), 3),
    (M.MAVLink_ember_action_message(1, 0, 0, 0), C.SYSID_WORLD),  # actions come from drone ids only
    (M.MAVLink_ember_observation_message(1, 300, 0, 300, [0] * 25, [0] * 25, 0, 0, 0, 0, 0, 0, 0, 0.0, [0] * 8), 3),
    (M.MAVLink_ember_observation_message(1, 0, 0, 7, [0] * 25, [0] * 25, 0, 0, 0, 0, 0, 0, 0, 0.0, [0] * 8), 3),
    (M.MAVLink_ember_observation_message(1, 0, 0, 300, [0] * 25, [0] * 25, 0, 0, 1 << 24, 0, 0, 0, 0, 0.0, [0] * 8), 3),
    (M.MAVLink_ember_observation_message(1, 0, 0, 300, [0] * 25, [0] * 25, 1 << 49, 0, 0, 0, 0, 0, 0, 0.0, [0] * 8), 3),
    (M.MAVLink_ember_observation_message(1, 0, 0, 300, [0] * 25, [0] * 25, 0, 0, 0, 0, 10001, 0, 0, 0.0, [0] * 8), 3),
    (M.MAVLink_ember_observation_message(1, 0, 0, 300, [0] * 25, [0] * 25, 0, 0, 0, 0, 0, 0, C.MAX_MODE + 1, 0.0,
                                         [0] * 8), 3),
    (M.MAVLink_ember_observation_message(1, 0, 0, 300, [0] * 25, [0] * 25, 0, 0, 0, 0, 0, 0, 0, float("nan"),
                                         [0] * 8), 3),
    (M.MAVLink_ember_fire_detection_message(1, 0, 0, 1, 1), 3),
    (M.MAVLink_ember_fire_detection_message(1, 0, 0, 0, 0), 3),
    (M.MAVLink_ember_payload_drop_message(1, 0, 0, 4, 0, 0), 3),
    (M.MAVLink_ember_join_request_message(1, 1, 251, 1, b""), C.SYSID_UNASSIGNED),
    (M.MAVLink_ember_join_request_message(1, 1, 0, 0, b""), C.SYSID_UNASSIGNED),
    (M.MAVLink_ember_join_request_message(1, 1, 0, 1, b"\x01bad"), C.SYSID_UNASSIGNED),
    (M.MAVLink_ember_join_reply_message(1, 1, 300, 1, 0, 5, 0), C.SYSID_WORLD),
    (M.MAVLink_ember_join_reply_message(1, 1, 300, 1, 3, 1, 0), C.SYSID_WORLD),
    (M.MAVLink_ember_join_reply_message(1, 1, 300, 1, 3, 0, 0), 3),
    (M.MAVLink_ember_tick_message(1, 1, 1, 1, 4), C.SYSID_WORLD),
])
def test_out_of_range_rejected_on_both_sides(msg, sysid):
    with pytest.raises(ProtocolError) as err:
        Encoder(sysid).pack(msg)
    assert err.value.reason == "out_of_range"
    frame = Encoder(sysid).pack(msg, validate=False)
    dec = Decoder()
    with pytest.raises(ProtocolError) as err:
        dec.decode(frame)
    assert err.value.reason == "out_of_range"
    assert dec.rejected["out_of_range"] == 1


def test_values_not_fitting_the_wire_type():
    with pytest.raises(ProtocolError) as err:
        Encoder(3).pack(M.MAVLink_ember_action_message(2**32, 0, 0, 0))
    assert err.value.reason == "out_of_range"


# what the ground-station bridge sends through Encoder.pack_fields: plain, arrays, a char array, extensions
i16 = st.integers(-2**15, 2**15 - 1)
i32 = st.integers(-2**31, 2**31 - 1)
_FAST = {
    M.MAVLINK_MSG_ID_HEARTBEAT: st.tuples(u8, u8, u8, u32, u8, st.just(3)),
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: st.tuples(u32, i32, i32, i32, i32, i16, i16, i16, u16),
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: st.tuples(u32, f32, f32, f32, f32, f32, f32),
    M.MAVLINK_MSG_ID_SYS_STATUS: st.tuples(u32, u32, u32, u16, u16, i16, st.integers(-128, 127),
                                           u16, u16, u16, u16, u16, u16),  # extensions left out
    M.MAVLINK_MSG_ID_BATTERY_STATUS: st.tuples(u8, u8, u8, i16, st.lists(u16, min_size=10, max_size=10), i16, i32,
                                               i32, st.integers(-128, 127), i32, u8,
                                               st.lists(u16, min_size=4, max_size=4), u8, u32),
    M.MAVLINK_MSG_ID_STATUSTEXT: st.tuples(u8, st.binary(max_size=50), u16, u8),
    M.MAVLINK_MSG_ID_COMMAND_ACK: st.tuples(u16, u8, u8, i32, u8, u8),
}


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(sorted(_FAST)).flatmap(lambda m: st.tuples(st.just(m), _FAST[m])), drone_ids,
       st.booleans())
def test_pack_fields_is_pack_byte_for_byte(msg_values, sysid, signed):
    msgid, values = msg_values
    key = b"k" * 32 if signed else None
    fast, slow = Encoder(sysid, 1, signing_key=key), Encoder(sysid, 1, signing_key=key)
    for _ in range(2):  # the sequence number and the signing clock advance alike
        a = fast.pack_fields(msgid, *values)
        b = slow.pack(layout(msgid).cls(*values))
        if signed:  # the same but for the 6-byte timestamp (a clock read) and the signature over it
            assert a[:-13] == b[:-13] and a[-13] == b[-13]
            decoded = Decoder(signing_key=key).decode(a)
        else:
            assert a == b
            decoded = decode(a)
        assert decoded.to_dict() == layout(msgid).cls(*values).to_dict()


def test_pack_fields_names_what_is_wrong():
    enc = Encoder(3)
    with pytest.raises(TypeError, match="'battery_remaining'"):
        enc.pack_fields(M.MAVLINK_MSG_ID_SYS_STATUS, 0, 0, 0, 0, 0, 0)
    with pytest.raises(ProtocolError) as err:
        enc.pack_fields(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 2**32, 0, 0, 0, 0, 0, 0, 0, 0)
    assert err.value.reason == "out_of_range"
    with pytest.raises(ValueError, match="range checks"):  # our own messages keep theirs
        enc.pack_fields(C.MSG_ACTION, 1, 0, 0, 0)


def _act(sysid=3, tick=5):
    return Encoder(sysid, C.COMP_AGENT).pack(M.MAVLink_ember_action_message(tick, 1, 0, 0))


@pytest.mark.parametrize("frame, reason", [
    (b"", "truncated"),
    (b"\xfd\x05", "truncated"),
    (_act()[:-1], "truncated"),
    (_act() + b"\x00", "too_long"),
    (_act() + _act(), "too_long"),
    (b"\xfe" + _act()[1:], "bad_magic"),
    (bytes([0xFD, 0, 2]) + _act()[3:], "bad_flags"),
    (_act()[:-2] + bytes([_act()[-2] ^ 1, _act()[-1]]), "bad_crc"),
    (_act()[:7] + b"\x01\x00\x00" + _act()[10:], "bad_crc"),  # msgid 1 (SYS_STATUS): CRC extra differs
    (_act()[:7] + b"\xff\xff\xff" + _act()[10:], "unknown_msgid"),
    (bytes([0xFD, 200]) + _act()[2:10] + bytes(202), "too_long"),  # payload longer than the message
    ("not bytes", "bad_type"),
])
def test_malformed_reasons(frame, reason):
    dec = Decoder()
    with pytest.raises(ProtocolError) as err:
        dec.decode(frame)
    assert err.value.reason == reason
    assert dec.rejected[reason] == 1
    assert dec.try_decode(frame) is None
    assert dec.rejected[reason] == 2
    if reason != "bad_type":
        assert check_frame(frame) == reason  # the recorder's up-link check is the same framer


def test_expectations():
    dec = Decoder(expected_sysid=3)
    assert dec.decode(_act(3)).get_srcSystem() == 3
    with pytest.raises(ProtocolError, match="sysid_mismatch"):
        dec.decode(_act(4))
    assert decode(_act(4), expected_sysid=4).move == 1
    with pytest.raises(ProtocolError, match="compid_mismatch"):
        dec.decode(_act(3), expected_compid=C.COMP_VEHICLE)
    with pytest.raises(ProtocolError, match="unexpected_msg"):
        dec.decode(_act(3), allowed={C.MSG_OBSERVATION})
    assert dec.decode(_act(3, tick=5), last_tick=5).tick == 5
    with pytest.raises(ProtocolError) as err:
        dec.decode(_act(3, tick=4), last_tick=5)
    assert err.value.reason == "tick_backwards"
    assert dec.accepted == 2
    assert sum(dec.rejected.values()) == 4


def _mutate(rng: random.Random, frame: bytes, pool) -> tuple[bytes, bool]:
    """(mutated frame, must be rejected)."""
    kind = rng.randrange(7)
    b = bytearray(frame)
    if kind == 0:  # one bit flip: CRC-16 detects every single-bit error
        i = rng.randrange(len(b) * 8)
        b[i // 8] ^= 1 << (i % 8)
        return bytes(b), True
    if kind == 1:  # several bit flips
        for _ in range(rng.randrange(2, 8)):
            i = rng.randrange(len(b) * 8)
            b[i // 8] ^= 1 << (i % 8)
        return bytes(b), False
    if kind == 2:  # truncation
        return bytes(b[: rng.randrange(len(b))]), True
    if kind == 3:  # trailing garbage
        return bytes(b) + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20))), True
    if kind == 4:  # random bytes
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300))), False
    if kind == 5:  # random bytes behind a plausible header
        return bytes(b[:10]) + bytes(rng.randrange(256) for _ in range(rng.randrange(0, 260))), False
    return bytes(b) + rng.choice(pool), True  # two frames


FRAMING_REASONS = frozenset({"truncated", "too_long", "bad_magic", "bad_flags", "unknown_msgid", "bad_crc"})


def _fuzz(pool, n: int, seed: int) -> None:
    rng = random.Random(seed)
    decoders = (Decoder(), Decoder(reference=True))
    fields_decoder = Decoder()
    for _ in range(n):
        frame, must_reject = _mutate(rng, rng.choice(pool), pool)
        results = []
        for dec in decoders:
            try:
                results.append(dec.decode(frame).to_dict())
            except ProtocolError as err:
                assert isinstance(err.reason, str) and err.reason
                results.append(err.reason)
        if must_reject:
            assert all(isinstance(r, str) for r in results), (frame.hex(), results)
        # the framing-only check (no unpacking) gives the Decoder's reason for every framing fault
        framing = results[0] if isinstance(results[0], str) and results[0] in FRAMING_REASONS else None
        assert check_frame(frame) == framing, (frame.hex(), results)
        # the fast path and pymavlink's own decode agree on acceptance and content
        assert isinstance(results[0], str) == isinstance(results[1], str), (frame.hex(), results)
        if not isinstance(results[0], str):
            assert results[0] == results[1]
        # decode_fields (no message object) accepts and rejects exactly as decode, with the same content
        assert _fields_or_reason(fields_decoder, frame) == _message_or_reason(decoders[0], frame), frame.hex()


def _message_or_reason(dec: Decoder, frame: bytes):
    try:
        msg = dec.decode(frame)
    except ProtocolError as err:
        return err.reason
    return msg.get_msgId(), msg.get_srcSystem(), {k: getattr(msg, k) for k in msg.get_fieldnames()}


def _fields_or_reason(dec: Decoder, frame: bytes):
    try:
        msgid, sysid, fields = dec.decode_fields(frame)
    except ProtocolError as err:
        return err.reason
    return msgid, sysid, fields._asdict()


def test_fuzz_fast(pool):
    _fuzz(pool, 2000, seed=11)


@pytest.mark.slow
def test_fuzz_100k(pool):
    _fuzz(pool, 100_000, seed=12)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_only_protocol_errors(data):
    try:
        Decoder().decode(data)
    except ProtocolError:
        pass


def test_heartbeat_and_standard_messages(pool):
    types = {decode(f).get_type() for f in pool}
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "BATTERY_STATUS", "STATUSTEXT"} <= types


@pytest.mark.parametrize("kwargs, reason", [
    ({}, None), ({"expected_sysid": 7}, None), ({"expected_sysid": 8}, "sysid_mismatch"),
    ({"expected_compid": C.COMP_AGENT}, None), ({"expected_compid": C.COMP_VEHICLE}, "compid_mismatch"),
    ({"allowed": {C.MSG_ACTION}}, None), ({"allowed": {C.MSG_OBSERVATION}}, "unexpected_msg"),
    ({"last_tick": 5}, None), ({"last_tick": 6}, "tick_backwards")])
def test_decode_fields_takes_decodes_checks_and_gives_its_reasons(kwargs, reason):
    from protocol.observation_codec import action_from_fields, decode_action, encode_action

    frame = encode_action(5, 3, True, 2, Encoder(7, C.COMP_AGENT))
    by_message, by_fields = Decoder(), Decoder()
    if reason is None:
        msgid, sysid, fields = by_fields.decode_fields(frame, **kwargs)
        assert (msgid, sysid) == (C.MSG_ACTION, 7)
        assert action_from_fields(sysid, fields) == decode_action(by_message.decode(frame, **kwargs))
    else:
        with pytest.raises(ProtocolError) as a:
            by_message.decode(frame, **kwargs)
        with pytest.raises(ProtocolError) as b:
            by_fields.decode_fields(frame, **kwargs)
        assert a.value.reason == b.value.reason == reason
        assert by_fields.rejected == by_message.rejected == {reason: 1}


def test_decode_fields_refuses_a_move_out_of_range_so_the_world_trusts_what_it_gives():
    """The world node takes a drone's move as decode_fields gives it (no clamp after it: issue 46's one check
    per boundary), so a move above STAY must never come out of it."""
    from core.actions import STAY

    msg = M.MAVLink_ember_action_message(5, STAY + 1, 0, 2)
    frame = Encoder(7, C.COMP_AGENT).pack(msg, validate=False)
    dec = Decoder()
    with pytest.raises(ProtocolError, match="out_of_range"):
        dec.decode_fields(frame, expected_sysid=7, allowed={C.MSG_ACTION})
    assert dec.rejected == {"out_of_range": 1}
