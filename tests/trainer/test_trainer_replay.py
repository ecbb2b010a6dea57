"""The shared replay buffer: ring semantics, unbiased sampling, exact resume."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trainer.replay import ReplayBuffer

DIM = 3


def _transitions(start: int, n: int):
    """n transitions whose every field encodes its global index (start..start+n-1)."""
    i = np.arange(start, start + n)
    obs = np.repeat(i[:, None], DIM, axis=1).astype(np.float32)
    return obs, i % 8, i.astype(np.float32), obs + 0.5, i % 2 == 0


def _ids(buf: ReplayBuffer) -> set[int]:
    return set(buf.reward[: len(buf)].astype(int).tolist())


def test_add_fills_then_wraps_overwriting_the_oldest():
    buf = ReplayBuffer(10, DIM, seed=0)
    buf.add_batch(*_transitions(0, 7))
    assert len(buf) == 7 and buf.pos == 7 and _ids(buf) == set(range(7))
    buf.add_batch(*_transitions(7, 7))
    assert len(buf) == 10 and buf.pos == 4 and buf.added == 14
    assert _ids(buf) == set(range(4, 14))
    # the slots hold consistent rows: obs, action, next_obs and done all belong to the same transition
    ids = buf.reward.astype(int)
    np.testing.assert_array_equal(buf.obs[:, 0], ids)
    np.testing.assert_array_equal(buf.next_obs[:, 2], ids + 0.5)
    np.testing.assert_array_equal(buf.action, ids % 8)
    np.testing.assert_array_equal(buf.done, ids % 2 == 0)
    np.testing.assert_array_equal(ids[:4], [10, 11, 12, 13])  # wrapped into the first slots


def test_batch_larger_than_capacity_keeps_the_newest():
    buf = ReplayBuffer(10, DIM, seed=0)
    buf.add_batch(*_transitions(0, 3))
    buf.add_batch(*_transitions(3, 25))
    assert len(buf) == 10 and _ids(buf) == set(range(18, 28))
    buf.add_batch(*_transitions(28, 1))
    assert _ids(buf) == set(range(19, 29))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 12), st.lists(st.integers(0, 30), min_size=1, max_size=8))
def test_every_transition_sits_in_the_slot_of_its_index(capacity, sizes):
    """Transition i (counted from the first ever added) is in slot i mod capacity while it is kept."""
    buf, added = ReplayBuffer(capacity, DIM, seed=0), 0
    for n in sizes:
        buf.add_batch(*_transitions(added, n))
        added += n
    kept = np.arange(max(added - capacity, 0), added)
    assert len(buf) == kept.size and buf.pos == added % capacity
    slots = kept % capacity
    np.testing.assert_array_equal(buf.reward[slots], kept)
    np.testing.assert_array_equal(buf.obs[slots, 1], kept)
    np.testing.assert_array_equal(buf.next_obs[slots, 0], kept + 0.5)
    np.testing.assert_array_equal(buf.action[slots], kept % 8)
    np.testing.assert_array_equal(buf.done[slots], kept % 2 == 0)


def test_scalar_done_and_shape_checks():
    buf = ReplayBuffer(5, DIM)
    obs, act, rew, nxt, _ = _transitions(0, 4)
    buf.add_batch(obs, act, rew, nxt, True)
    assert buf.done[:4].all()
    buf.add_batch(obs[:0], act[:0], rew[:0], nxt[:0], False)
    assert len(buf) == 4
    with pytest.raises(ValueError, match="shape"):
        buf.add_batch(obs[:, :2], act, rew, nxt, False)
    with pytest.raises(ValueError, match="shape"):
        buf.add_batch(obs, act[:3], rew, nxt, False)
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(5, DIM).sample(4)


@pytest.mark.parametrize("capacity,added", [(50, 37), (40, 93)])
def test_sampling_is_uniform_over_the_filled_part(capacity, added):
    buf = ReplayBuffer(capacity, DIM, seed=123)
    for start in range(0, added, 9):
        buf.add_batch(*_transitions(start, min(9, added - start)))
    live = _ids(buf)
    n_live = len(live)
    draws = 200_000
    batch = buf.sample(draws)
    ids = batch.reward.astype(int)
    assert set(ids.tolist()) == live  # only filled slots, every one of them
    np.testing.assert_array_equal(batch.obs[:, 0], ids)  # rows stay together
    counts = np.bincount(ids - min(live), minlength=n_live)
    expected = draws / n_live
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    # df = n_live - 1 <= 49: the 99.99% quantile of chi^2(49) is about 94
    assert chi2 < 94, chi2
    assert np.abs(counts - expected).max() < 6 * np.sqrt(expected)


def test_sample_uses_the_given_rng_or_its_own():
    buf = ReplayBuffer(30, DIM, seed=5)
    buf.add_batch(*_transitions(0, 30))
    a = buf.sample(16, np.random.default_rng(9)).reward
    b = buf.sample(16, np.random.default_rng(9)).reward
    np.testing.assert_array_equal(a, b)
    own = [ReplayBuffer(30, DIM, seed=s) for s in (5, 5, 6)]
    for b in own:
        b.add_batch(*_transitions(0, 30))
    x, y, z = (b.sample(16).reward for b in own)
    np.testing.assert_array_equal(x, y)
    assert not np.array_equal(x, z)


def test_state_dict_round_trip_continues_identically():
    buf = ReplayBuffer(20, DIM, seed=7)
    buf.add_batch(*_transitions(0, 27))
    buf.sample(5)
    state = buf.state_dict()
    other = ReplayBuffer(20, DIM, seed=999)
    other.load_state_dict(state)
    assert (len(other), other.pos, other.added) == (len(buf), buf.pos, buf.added)
    for _ in range(3):
        x, y = buf.sample(8), other.sample(8)
        for a, b in zip(x, y, strict=True):
            np.testing.assert_array_equal(a, b)
    buf.add_batch(*_transitions(27, 4))
    other.add_batch(*_transitions(27, 4))
    np.testing.assert_array_equal(buf.reward, other.reward)
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(21, DIM).load_state_dict(state)
