from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.observation import _ARRAY_FIELDS, Observations
from emberswarm.bench.protocol import sample_observations
from protocol import constants as C
from protocol.codec import Decoder, Encoder, ProtocolError
from protocol.observation_codec import (
    decode_action,
    decode_observation,
    decode_observations,
    encode_action,
    encode_observation,
    encode_observations,
    observation_message,
    observations_from_fields,
    pack_mask,
    pack_masks,
    unpack_mask,
    unpack_masks,
)

DTYPES = {"drone_id": np.int64, "x": np.int64, "y": np.int64, "rho_fire": np.uint16, "rho_cov": np.uint16,
          "seen": np.bool_, "burning": np.bool_, "drones": np.bool_, "payload": np.int64, "energy": np.int64,
          "cooldown": np.int64, "mode": np.int64, "reward": np.float32, "n_new": np.int64}


def assert_row_equal(got: Observations, obs: Observations, row: int) -> None:
    assert got.tick == obs.tick and got.grid == obs.grid and len(got) == 1
    want = obs.rows(slice(row, row + 1))
    for f in _ARRAY_FIELDS:
        a, b = getattr(got, f), getattr(want, f)
        assert a.dtype == DTYPES[f], f
        assert a.shape == b.shape, f
        assert np.array_equal(a, b), f


def test_roundtrip_every_row(obs):
    dec = Decoder()
    for row in range(len(obs)):
        drone = int(obs.drone_id[row])
        frame = encode_observation(obs, row, Encoder(drone, C.COMP_VEHICLE))
        assert_row_equal(decode_observation(dec.decode(frame, expected_sysid=drone)), obs, row)


def test_a_tick_of_observations_decodes_at_once_into_the_rows_it_was_encoded_from(obs):
    """decode_observations (a drone process's K drones of one tick) equals joining the rows decoded one by one,
    array for array with the same dtypes and shapes; and equals the rows sent, in the order given."""
    dec = Decoder()
    order = list(range(len(obs)))[::-1]
    msgs = [dec.decode(encode_observation(obs, r, Encoder(int(obs.drone_id[r])))) for r in order]
    got = decode_observations(msgs)
    joined = Observations.concat([decode_observation(m) for m in msgs])
    want = obs.rows(np.array(order))
    assert (got.tick, got.grid) == (joined.tick, joined.grid) == (want.tick, want.grid)
    for f in _ARRAY_FIELDS:
        a = getattr(got, f)
        assert a.dtype == DTYPES[f] and a.flags.c_contiguous, f
        assert a.shape == getattr(joined, f).shape == getattr(want, f).shape, f
        assert np.array_equal(a, getattr(joined, f)) and np.array_equal(a, getattr(want, f)), f
    with pytest.raises(ProtocolError, match="not EMBER_OBSERVATION"):
        decode_observations([*msgs, dec.decode(encode_action(1, 2, False, 0, Encoder(1, C.COMP_AGENT)))])
    # from the fields alone (Decoder.decode_fields: no message objects), the same arrays
    fields = [Decoder().decode_fields(encode_observation(obs, r, Encoder(int(obs.drone_id[r]))))[2] for r in order]
    again = observations_from_fields([int(obs.drone_id[r]) for r in order], fields)
    for f in _ARRAY_FIELDS:
        assert getattr(again, f).dtype == DTYPES[f] and np.array_equal(getattr(again, f), getattr(got, f)), f


def test_bulk_encoder_matches_single(obs):
    encs = {int(d): Encoder(int(d)) for d in obs.drone_id}
    bulk = encode_observations(obs, encs)
    single = [encode_observation(obs, r, Encoder(int(obs.drone_id[r]))) for r in range(len(obs))]
    assert bulk == single


def test_pymavlink_mavlink_object_gives_the_same_frame(obs):
    a = encode_observation(obs, 2, Encoder(3))
    b = encode_observation(obs, 2, Encoder(3).mav)
    assert a == b
    assert bytes(observation_message(obs, 2).pack(Encoder(3).mav)) == a


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31), st.integers(C.GRID_MIN, C.GRID_MAX), st.integers(1, 250),
       st.floats(width=32, allow_nan=False, allow_infinity=False), st.sampled_from([0, 1]))
def test_roundtrip_hypothesis(seed, grid, drone, reward, edge):
    obs = sample_observations(1, grid=grid, seed=seed)
    obs.drone_id[0] = drone
    obs.reward[0] = reward
    if edge:  # range edges
        obs.tick = 2**32 - 1
        obs.x[0] = obs.y[0] = grid - 1
        obs.rho_fire[0] = 65535
        obs.payload[0], obs.energy[0], obs.cooldown[0], obs.mode[0] = 255, C.MAX_ENERGY, 255, C.MAX_MODE
        obs.seen[0] = True
        obs.burning[0] = True
        obs.drones[0] = True
        obs.drones[0, 3, 3] = False
    frame = encode_observation(obs, 0, Encoder(drone))
    assert_row_equal(decode_observation(Decoder().decode(frame)), obs, 0)


def test_mask_bit_layout():
    m = np.zeros((7, 7), dtype=bool)
    m[0, 0] = True  # row 0 = dy -3 (south), col 0 = dx -3 (west)
    m[6, 2] = True
    assert pack_mask(m) == (1 << 0) | (1 << (6 * 7 + 2))
    assert np.array_equal(unpack_mask(pack_mask(m)), m)


def test_one_mask_packer_for_every_message_49_bits_both_ways():
    masks = np.random.default_rng(0).random((20, 7, 7)) < 0.3
    bits = pack_masks(masks)
    assert all(0 <= b < 1 << 49 for b in bits) and bits == [pack_mask(m) for m in masks]
    assert np.array_equal(unpack_masks(bits), masks)
    assert pack_mask(np.eye(7, dtype=bool)) == sum(1 << (8 * i) for i in range(7))
    with pytest.raises(ProtocolError, match="above 48"):
        unpack_masks([1 << 49])


@pytest.mark.parametrize("field, value", [
    ("x", 300), ("y", -1), ("payload", 256), ("energy", C.MAX_ENERGY + 1), ("cooldown", 256), ("mode", C.MAX_MODE + 1),
    ("drone_id", 0), ("drone_id", 251), ("reward", np.inf)])
def test_encode_rejects_out_of_range(field, value):
    obs = sample_observations(2)
    getattr(obs, field)[0] = value
    with pytest.raises(ProtocolError) as err:
        encode_observation(obs, 0, Encoder(max(1, min(250, int(obs.drone_id[0])))))
    assert err.value.reason in ("out_of_range", "sysid_mismatch")


def test_encode_rejects_centre_drone_and_wrong_encoder():
    obs = sample_observations(2)
    with pytest.raises(ProtocolError, match="sysid_mismatch"):
        encode_observation(obs, 0, Encoder(2))
    obs.drones[0, 3, 3] = True
    with pytest.raises(ProtocolError, match="out_of_range"):
        encode_observation(obs, 0, Encoder(1))
    obs.drones[0, 3, 3] = False
    obs.tick = 2**32
    with pytest.raises(ProtocolError, match="out_of_range"):
        encode_observation(obs, 0, Encoder(1))
    with pytest.raises(ProtocolError, match="out_of_range"):
        encode_observation(obs, 5, Encoder(1))  # no such row


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 8), st.booleans(), st.integers(0, 2**32 - 1), st.integers(1, 250))
def test_action_roundtrip(tick, move, drop, version, drone):
    frame = encode_action(tick, move, drop, version, Encoder(drone, C.COMP_AGENT))
    assert frame == encode_action(tick, move, drop, version, Encoder(drone, C.COMP_AGENT).mav)
    a = decode_action(Decoder().decode(frame, expected_sysid=drone))
    assert a == (drone, tick, move, drop, version)


@pytest.mark.parametrize("args", [(0, 9, 0, 0), (0, -1, 0, 0), (0, 0, 2, 0), (-1, 0, 0, 0), (0, 0, 0, 2**32)])
def test_action_rejects(args):
    with pytest.raises(ProtocolError, match="out_of_range"):
        encode_action(*args, Encoder(1, C.COMP_AGENT))


def test_action_from_non_drone_rejected():
    with pytest.raises(ProtocolError, match="out_of_range"):
        encode_action(0, 0, 0, 0, Encoder(C.SYSID_WORLD))


def test_decode_wrong_type():
    frame = encode_action(0, 0, 0, 0, Encoder(1, C.COMP_AGENT))
    with pytest.raises(ProtocolError, match="unexpected_msg"):
        decode_observation(Decoder().decode(frame))
