from __future__ import annotations

import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import constants as C
from protocol.errors import ProtocolError
from protocol.payloads import (
    MAX_TRANSITIONS,
    Snapshot,
    Transitions,
    decode_policy,
    decode_snapshot,
    decode_transitions,
    encode_policy,
    encode_snapshot,
    encode_transitions,
    quantise_rho,
)


def transitions(b=5, seed=0, action_dtype=np.int64):
    rng = np.random.default_rng(seed)
    return Transitions(7, 3, rng.random((b, 54), dtype=np.float32), rng.integers(0, 8, b).astype(action_dtype),
                       rng.normal(size=b).astype(np.float32), rng.random((b, 54), dtype=np.float32),
                       rng.random(b) < 0.5)


def _eq_transitions(a, b):
    assert (a.drone_id, a.policy_version) == (b.drone_id, b.policy_version)
    for f in ("obs", "action", "reward", "next_obs", "done"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), f


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 300), st.integers(0, 2**31), st.sampled_from([np.int64, np.uint8]))
def test_transitions_roundtrip(b, seed, dtype):
    t = transitions(b, seed, dtype)
    _eq_transitions(decode_transitions(encode_transitions(t)), t)


@pytest.mark.parametrize("change", [
    lambda t: setattr(t, "obs", t.obs.astype(np.float64)),
    lambda t: setattr(t, "obs", t.obs[:, :53]),
    lambda t: setattr(t, "action", t.action.astype(np.int32)),
    lambda t: setattr(t, "action", t.action + 9),
    lambda t: setattr(t, "reward", t.reward[:-1]),
    lambda t: setattr(t, "done", t.done.astype(np.uint8)),
    lambda t: setattr(t, "drone_id", 0),
    lambda t: setattr(t, "drone_id", 251),
    lambda t: setattr(t, "policy_version", -1),
    lambda t: t.reward.__setitem__(0, np.nan),
    lambda t: setattr(t, "action", t.action[:0]),
])
def test_transitions_encode_rejects(change):
    t = transitions()
    change(t)
    with pytest.raises(ProtocolError):
        encode_transitions(t)


def _corruptions(data: bytes, rng: random.Random):
    yield data[:-1]
    yield data + b"\0"
    yield b"XXXX" + data[4:]
    yield data[:4] + b"\x02\x00" + data[6:]
    yield data[: rng.randrange(len(data))]
    yield bytes(rng.randrange(256) for _ in range(rng.randrange(64)))


def test_transitions_decode_rejects():
    rng = random.Random(0)
    data = encode_transitions(transitions())
    for bad in _corruptions(data, rng):
        with pytest.raises(ProtocolError):
            decode_transitions(bad)
    b = bytearray(data)
    b[-1] = 2  # done byte
    with pytest.raises(ProtocolError, match="out_of_range"):
        decode_transitions(bytes(b))
    b = bytearray(data)
    b[20:24] = np.float32(np.inf).tobytes()  # obs[0, 0]
    with pytest.raises(ProtocolError, match="non_finite"):
        decode_transitions(bytes(b))
    b = bytearray(data)
    b[16:20] = (MAX_TRANSITIONS + 1).to_bytes(4, "little")
    with pytest.raises(ProtocolError):
        decode_transitions(bytes(b))
    with pytest.raises(ProtocolError, match="bad_type"):
        decode_transitions("text")


def test_transitions_bit_flips_only_protocol_errors():
    rng = random.Random(1)
    data = encode_transitions(transitions(3))
    for _ in range(500):
        b = bytearray(data)
        i = rng.randrange(len(b) * 8)
        b[i // 8] ^= 1 << (i % 8)
        try:
            decode_transitions(bytes(b))
        except ProtocolError:
            pass


def policy():
    rng = np.random.default_rng(0)
    return {"fc1.weight": rng.random((64, 54), dtype=np.float32), "fc1.bias": rng.random(64, dtype=np.float32),
            "out.weight": rng.random((8, 64), dtype=np.float32)}


def test_policy_roundtrip():
    v, t = decode_policy(encode_policy(2**40, policy()))
    assert v == 2**40
    want = policy()
    assert set(t) == set(want)
    for k in want:
        assert t[k].dtype == np.float32 and np.array_equal(t[k], want[k])


@pytest.mark.parametrize("tensors", [
    {}, {"a b": np.zeros(2, np.float32)}, {"w": np.zeros(2, np.float64)}, {"w": [1.0]},
    {"w": np.array([np.nan], np.float32)}, {3: np.zeros(2, np.float32)}])
def test_policy_encode_rejects(tensors):
    with pytest.raises(ProtocolError):
        encode_policy(1, tensors)


def test_policy_decode_rejects():
    rng = random.Random(2)
    data = encode_policy(1, policy())
    for bad in _corruptions(data, rng):
        with pytest.raises(ProtocolError):
            decode_policy(bad)
    for _ in range(300):
        b = bytearray(data)
        i = rng.randrange(min(len(b), 400) * 8)  # header and safetensors JSON
        b[i // 8] ^= 1 << (i % 8)
        try:
            decode_policy(bytes(b))
        except ProtocolError:
            pass


def snapshot(n=37, d=5, seed=0, float_rho=False):
    rng = np.random.default_rng(seed)
    rho = rng.random((n, n)) * 5 if float_rho else rng.integers(0, 65536, (n, n)).astype(np.uint16)
    return Snapshot(9, n, rng.integers(0, 4, (n, n)).astype(np.uint8), rho,
                    rng.integers(0, 65536, (n, n)).astype(np.uint16), rng.random((n, n)) < 0.5,
                    np.arange(1, d + 1, dtype=np.int64), rng.integers(0, n, (d, 2)).astype(np.int64))


@pytest.mark.parametrize("n, d", [(8, 0), (37, 5), (300, 50)])
def test_snapshot_roundtrip(n, d):
    s = snapshot(n, d)
    got = decode_snapshot(encode_snapshot(s))
    assert (got.tick, got.grid) == (s.tick, s.grid)
    for f in ("state", "rho_fire", "rho_cov", "seen", "drone_id", "drone_xy"):
        a, b = getattr(got, f), getattr(s, f)
        assert a.dtype == b.dtype and np.array_equal(a, b), f


def test_snapshot_float_rho_is_quantised():
    s = snapshot(float_rho=True)
    got = decode_snapshot(encode_snapshot(s))
    assert np.array_equal(got.rho_fire, quantise_rho(s.rho_fire))
    assert np.abs(got.rho_fire * 0.001 - s.rho_fire).max() <= 0.0005 + 1e-9


def test_snapshot_rejects():
    rng = random.Random(3)
    data = encode_snapshot(snapshot())
    for bad in _corruptions(data, rng):
        with pytest.raises(ProtocolError):
            decode_snapshot(bad)
    s = snapshot()
    s.state[0, 0] = 4
    with pytest.raises(ProtocolError):
        encode_snapshot(s)
    s = snapshot()
    s.drone_xy[0, 0] = 37
    with pytest.raises(ProtocolError):
        encode_snapshot(s)
    b = bytearray(data)
    b[16] = 9  # state of cell 0
    with pytest.raises(ProtocolError, match="out_of_range"):
        decode_snapshot(bytes(b))
    for _ in range(300):
        b = bytearray(data)
        i = rng.randrange(len(b) * 8)
        b[i // 8] ^= 1 << (i % 8)
        try:
            decode_snapshot(bytes(b))
        except ProtocolError:
            pass


def test_gossip_batch_roundtrip_and_rejections():
    from protocol import messages
    from protocol.codec import Decoder, Encoder
    from protocol.payloads import decode_gossip_batch, encode_gossip_batch

    enc = Encoder(7, C.COMP_AGENT)
    frames = [messages.map_gossip_frame(enc, 10, 7, 0, 5, 6, 0b101),
              messages.map_gossip_frame(enc, 9, 3, 1, 50, 60, (1 << 48))]
    data = encode_gossip_batch(frames, over_bandwidth=4)
    got, over = decode_gossip_batch(data)
    assert got == frames and over == 4
    msg = Decoder().decode(got[1])
    assert (msg.tick, msg.origin, msg.hops, msg.x, msg.y, msg.burning) == (9, 3, 1, 50, 60, 1 << 48)
    with pytest.raises(ProtocolError) as err:
        decode_gossip_batch(data[:-1])
    assert err.value.reason == "truncated"
    with pytest.raises(ProtocolError) as err:
        decode_gossip_batch(data + b"x")
    assert err.value.reason == "too_long"
    with pytest.raises(ProtocolError) as err:
        decode_gossip_batch(b"ESSN" + data[4:])
    assert err.value.reason == "bad_magic"
