"""The authenticated envelope (protocol/envelope.py): what opens, and every way a forgery is refused."""

from __future__ import annotations

import time

import pytest

from protocol import constants as C
from protocol import envelope
from protocol.envelope import OVERHEAD, PayloadAuth
from protocol.errors import ProtocolError
from protocol.signing import SigningKey

KEY = "ember/m/trainer/policy"


@pytest.fixture
def mission_key() -> SigningKey:
    return SigningKey(bytes(range(32)))


def _reason(auth: PayloadAuth, key: str, data, **kw) -> str:
    with pytest.raises(ProtocolError) as err:
        auth.open(key, data, **kw)
    return err.value.reason


def test_a_sealed_payload_opens_once_with_its_sender(mission_key):
    sender, receiver = PayloadAuth(mission_key), PayloadAuth(mission_key)
    data = sender.sealer(C.SYSID_TRAINER).seal(KEY, b"weights")
    assert len(data) == len(b"weights") + OVERHEAD
    assert receiver.open(KEY, data, senders={C.SYSID_TRAINER}) == (C.SYSID_TRAINER, b"weights")
    assert _reason(receiver, KEY, data) == "replay"  # the same sample again
    assert receiver.rejected == {"replay": 1}


def test_unsigned_missions_pass_payloads_as_they_are():
    off = PayloadAuth(None)
    assert not off.enabled and off.sealer(C.SYSID_WORLD).seal(KEY, b"x") == b"x"
    assert off.open(KEY, b"x") == (None, b"x")


def test_every_single_byte_change_is_refused(mission_key):
    auth = PayloadAuth(mission_key)
    data = auth.sealer(C.SYSID_TRAINER).seal(KEY, b"0123456789")
    for i in range(len(data)):
        forged = bytearray(data)
        forged[i] ^= 0x01
        with pytest.raises(ProtocolError):
            PayloadAuth(mission_key).open(KEY, bytes(forged), senders={C.SYSID_TRAINER})
    assert PayloadAuth(mission_key).open(KEY, data)[1] == b"0123456789"


def test_the_tag_binds_the_key_expression_and_the_context(mission_key):
    auth = PayloadAuth(mission_key)
    seal = auth.sealer(C.SYSID_WORLD).seal
    assert _reason(PayloadAuth(mission_key), "ember/m/world/status", seal(KEY, b"{}")) == "bad_tag"
    reply = seal("ember/m/world/config", b"{}", context=b"nonce-1")
    assert _reason(PayloadAuth(mission_key), "ember/m/world/config", reply, context=b"nonce-2") == "bad_tag"
    assert PayloadAuth(mission_key).open("ember/m/world/config", reply, context=b"nonce-1")[1] == b"{}"


def test_another_key_is_named_by_both_fingerprints(mission_key):
    other = SigningKey.generate()
    data = PayloadAuth(other).sealer(C.SYSID_TRAINER).seal(KEY, b"w")
    auth = PayloadAuth(mission_key)
    with pytest.raises(ProtocolError) as err:
        auth.open(KEY, data)
    assert err.value.reason == "wrong_key"
    assert envelope.fingerprint(other) in str(err.value) and envelope.fingerprint(mission_key) in str(err.value)
    assert mission_key.to_hex() not in str(err.value) and other.to_hex() not in str(err.value)
    # the fingerprint names a key without being it, and the envelope's key is not the MAVLink signing key
    assert envelope.fingerprint(mission_key) != envelope.fingerprint(other)
    assert envelope.derive_payload_key(mission_key) != mission_key.secret


def test_a_tag_made_up_under_the_public_fingerprint_is_refused(mission_key):
    auth = PayloadAuth(mission_key)
    genuine = auth.sealer(C.SYSID_WORLD).seal("ember/m/world/status", b"{}")
    # a forger copies a genuine header (the fingerprint is public) and puts its own payload and tag
    head = bytearray(genuine[:envelope.HEADER_BYTES])
    head[6] = C.SYSID_TRAINER  # the sender byte (after magic and format version)
    head[-4:] = len(b"evil").to_bytes(4, "little")
    forged = bytes(head) + b"evil" + bytes(envelope.TAG_BYTES)
    assert _reason(PayloadAuth(mission_key), KEY, forged) == "bad_tag"


def test_only_the_named_senders_are_taken(mission_key):
    drone = PayloadAuth(mission_key).sealer(7)
    assert _reason(PayloadAuth(mission_key), KEY, drone.seal(KEY, b"w"), senders={C.SYSID_TRAINER}) == "wrong_sender"


def test_a_bare_payload_on_a_signed_mission_is_unsigned(mission_key):
    assert _reason(PayloadAuth(mission_key), KEY, b"ESPW" + bytes(30)) == "unsigned"
    assert _reason(PayloadAuth(mission_key), KEY, b"") == "unsigned"


def test_truncated_and_oversized_envelopes_are_counted_never_a_crash(mission_key):
    auth = PayloadAuth(mission_key)
    data = PayloadAuth(mission_key).sealer(C.SYSID_TRAINER).seal(KEY, b"payload")
    reasons = {_reason(auth, KEY, data[:n]) for n in range(len(data))}
    assert reasons == {"unsigned", "truncated"}
    assert _reason(auth, KEY, data + b"x") == "too_long"
    huge = bytearray(data)
    huge[envelope.HEADER_BYTES - 4:envelope.HEADER_BYTES] = (envelope.MAX_PAYLOAD_BYTES + 1).to_bytes(4, "little")
    assert _reason(auth, KEY, bytes(huge)) == "too_long"
    assert sum(auth.rejected.values()) == len(data) + 2


def test_counters_rise_per_sender_and_key_and_across_a_restart(mission_key):
    auth = PayloadAuth(mission_key)
    first = auth.sealer(C.SYSID_TRAINER)
    a, b = first.seal(KEY, b"1"), first.seal(KEY, b"2")
    status = first.seal("ember/m/other", b"s")
    assert auth.open(KEY, b)[1] == b"2"
    assert _reason(auth, KEY, a) == "replay"  # older than one already taken
    assert auth.open("ember/m/other", status)[1] == b"s"  # another key's counter is its own
    restarted = PayloadAuth(mission_key).sealer(C.SYSID_TRAINER)  # a new process as the same sender
    assert auth.open(KEY, restarted.seal(KEY, b"3"))[1] == b"3"


def test_a_timestamp_outside_the_window_is_stale(mission_key, monkeypatch):
    old = PayloadAuth(mission_key).sealer(C.SYSID_TRAINER)
    real = time.time_ns
    monkeypatch.setattr(time, "time_ns", lambda: real() - int(2 * envelope.WINDOW_S * 1e9))
    data = old.seal(KEY, b"w")
    monkeypatch.setattr(time, "time_ns", real)
    assert _reason(PayloadAuth(mission_key), KEY, data) == "stale"


def test_unwrap_reads_without_the_key(mission_key):
    data = PayloadAuth(mission_key).sealer(C.SYSID_WORLD).seal(KEY, b"shown")
    assert envelope.unwrap(data) == b"shown" and envelope.unwrap(b"bare") == b"bare"
    with pytest.raises(ProtocolError):
        envelope.unwrap(data[:-1])
