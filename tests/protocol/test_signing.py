from __future__ import annotations

import base64
import pickle

import pytest

from protocol import constants as C
from protocol.codec import Decoder, Encoder, ProtocolError
from protocol.observation_codec import decode_action, encode_action
from protocol.signing import ENV_KEY, ENV_KEY_FILE, SigningKey, compute_signature, timestamp_now

KEY = SigningKey(bytes(range(32)))
OTHER = SigningKey(bytes(range(1, 33)))


def test_signed_frames_accepted_and_marked():
    enc = Encoder(4, C.COMP_AGENT, signing_key=KEY, link_id=2)
    dec = Decoder(KEY)
    frame = encode_action(1, 2, 0, 3, enc)
    assert frame[2] & 1 and len(frame) == 21 + 13
    msg = dec.decode(frame, expected_sysid=4)
    assert decode_action(msg).move == 2
    assert msg.get_signed() and msg.get_link_id() == 2
    # and the pymavlink path signs the same way
    msg2 = dec.decode(enc.pack(enc.mav.ember_action_encode(2, 3, 0, 3)))
    assert msg2.move == 3


def test_fast_signed_framing_matches_pymavlink():
    a = Encoder(4, signing_key=KEY)
    b = Encoder(4, signing_key=KEY)
    b.mav.signing.timestamp = a.mav.signing.timestamp = timestamp_now() + 10**6  # same clock on both
    msg = a.mav.ember_action_encode(7, 1, 1, 9)
    from protocol.codec import layout
    from protocol.observation_codec import _ACT_LAY
    fast = a.frame(_ACT_LAY, _ACT_LAY.struct.pack(7, 9, 1, 1))
    ref = bytes(msg.pack(b.mav))
    assert layout(msg.get_msgId()) is _ACT_LAY
    assert fast == ref


@pytest.mark.parametrize("make, reason", [
    (lambda: encode_action(1, 2, 0, 3, Encoder(4, C.COMP_AGENT)), "unsigned"),
    (lambda: encode_action(1, 2, 0, 3, Encoder(4, C.COMP_AGENT, signing_key=OTHER)), "bad_signature"),
])
def test_rejects_unsigned_and_wrong_key(make, reason):
    dec = Decoder(KEY)
    with pytest.raises(ProtocolError) as err:
        dec.decode(make())
    assert err.value.reason == reason
    assert dec.rejected[reason] == 1


def test_tampered_signature_and_timestamp():
    frame = bytearray(encode_action(1, 2, 0, 3, Encoder(4, C.COMP_AGENT, signing_key=KEY)))
    for pos in (-1, -8, -13):  # signature, timestamp, link id
        bad = bytearray(frame)
        bad[pos] ^= 0x40
        with pytest.raises(ProtocolError, match="bad_signature"):
            Decoder(KEY).decode(bytes(bad))


def test_replay_rejected_per_stream():
    enc = Encoder(4, C.COMP_AGENT, signing_key=KEY)
    dec = Decoder(KEY)
    f1 = encode_action(1, 2, 0, 3, enc)
    f2 = encode_action(2, 2, 0, 3, enc)
    dec.decode(f1)
    with pytest.raises(ProtocolError, match="replay"):
        dec.decode(f1)
    dec.decode(f2)
    with pytest.raises(ProtocolError, match="replay"):
        dec.decode(f1)  # older than the last seen
    # another stream (other sysid / compid / link) has its own clock
    dec.decode(encode_action(1, 2, 0, 3, Encoder(5, C.COMP_AGENT, signing_key=KEY)))
    dec.decode(encode_action(1, 2, 0, 3, Encoder(4, C.COMP_AGENT, signing_key=KEY, link_id=1)))
    assert dec.rejected["replay"] == 2


def test_old_new_stream_rejected():
    enc = Encoder(4, signing_key=KEY)
    enc.mav.signing.timestamp = 1  # the clock would be raised to now; force an old frame by hand:
    msg = enc.mav.ember_action_encode(1, 1, 0, 0)
    enc.mav.signing.timestamp = timestamp_now() - 120 * 100_000
    old = bytes(msg.pack(enc.mav))
    with pytest.raises(ProtocolError, match="replay"):
        Decoder(KEY).decode(old)
    assert Decoder(KEY, new_stream_max_age_s=None).decode(old).tick == 1


def test_signature_computation_is_mavlinks():
    frame = encode_action(1, 2, 0, 3, Encoder(4, signing_key=KEY))
    assert compute_signature(KEY.secret, frame[:-6]) == frame[-6:]


def test_signing_off_by_default_accepts_signed():
    frame = encode_action(1, 2, 0, 3, Encoder(4, signing_key=KEY))
    assert Decoder().decode(frame).move == 2


def test_signed_fuzz_only_protocol_errors(make_pool):
    import random

    pool = make_pool(1, signing_key=KEY)
    rng = random.Random(5)
    dec = Decoder(KEY, new_stream_max_age_s=None)
    for _ in range(1000):
        b = bytearray(rng.choice(pool))
        i = rng.randrange(len(b) * 8)
        b[i // 8] ^= 1 << (i % 8)
        with pytest.raises(ProtocolError):
            dec.decode(bytes(b))


def test_key_parsing(tmp_path):
    raw = bytes(range(32))
    assert SigningKey.from_text(raw.hex()) == KEY
    assert SigningKey.from_text(raw.hex().upper() + "\n") == KEY
    assert SigningKey.from_text(base64.b64encode(raw).decode()) == KEY
    assert SigningKey.from_text(base64.urlsafe_b64encode(raw).decode().rstrip("=")) == KEY
    for bad in ("", "00" * 31, "zz" * 32, base64.b64encode(raw[:31]).decode(), "!" * 44):
        with pytest.raises(ProtocolError, match="bad_key"):
            SigningKey.from_text(bad)
    (tmp_path / "k.hex").write_text(raw.hex() + "\n")
    (tmp_path / "k.bin").write_bytes(raw)
    assert SigningKey.from_file(tmp_path / "k.hex") == KEY
    assert SigningKey.from_file(tmp_path / "k.bin") == KEY
    with pytest.raises(ProtocolError, match="bad_key"):
        SigningKey.from_file(tmp_path / "missing")
    assert SigningKey.from_env({}) is None
    assert SigningKey.from_env({ENV_KEY: raw.hex()}) == KEY
    assert SigningKey.from_env({ENV_KEY_FILE: str(tmp_path / "k.bin")}) == KEY


def test_key_never_shown():
    k = SigningKey(bytes(range(32)))
    for text in (repr(k), str(k), repr(Encoder(3, signing_key=k)), repr(Decoder(k)), f"{k}"):
        assert bytes(range(32)).hex() not in text and bytes(range(32)).hex()[:16] not in text
    with pytest.raises(TypeError):
        pickle.dumps(k)
    try:
        SigningKey.from_text("ab" * 31 + "zz")
    except ProtocolError as err:
        assert "ab" * 5 not in str(err)


def test_decode_fields_checks_signatures_as_decode_does():
    dec = Decoder(KEY)
    signed = encode_action(7, 2, 0, 3, Encoder(4, C.COMP_AGENT, signing_key=KEY))
    msgid, sysid, fields = dec.decode_fields(signed)
    assert (msgid, sysid, fields.tick, fields.move) == (C.MSG_ACTION, 4, 7, 2)
    for frame, reason in ((encode_action(8, 2, 0, 3, Encoder(4, C.COMP_AGENT)), "unsigned"),
                          (encode_action(8, 2, 0, 3, Encoder(4, C.COMP_AGENT, signing_key=OTHER)), "bad_signature"),
                          (signed, "replay")):
        with pytest.raises(ProtocolError) as err:
            dec.decode_fields(frame)
        assert err.value.reason == reason
    assert dec.accepted == 1 and dec.rejected == {"unsigned": 1, "bad_signature": 1, "replay": 1}
