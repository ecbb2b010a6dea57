"""protocol.framing: the frames of a byte stream however the link cuts it (one byte at a time, several
frames a read, frames split across reads, noise between them), and of datagrams of one or several frames."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.codec import Decoder
from protocol.errors import ProtocolError
from protocol.framing import FrameReader

NOISE = st.binary(max_size=40).map(lambda b: b.replace(b"\xfd", b"\x00"))  # bytes that cannot start a frame


def _feed_in_pieces(reader: FrameReader, data: bytes, cuts: list[int]) -> list:
    out, last = [], 0
    for cut in [*sorted(c % (len(data) + 1) for c in cuts), len(data)]:
        out += reader.feed(data[last:cut]) if cut > last else []
        last = max(last, cut)
    return out


@given(st.data())
def test_a_stream_gives_back_every_frame_in_order_however_it_is_cut(pool, data):
    frames = data.draw(st.lists(st.sampled_from(pool), min_size=1, max_size=12))
    noise = data.draw(st.lists(NOISE, min_size=len(frames), max_size=len(frames)))
    stream = b"".join(n + f for n, f in zip(noise, frames, strict=True))
    cuts = data.draw(st.lists(st.integers(0, 10**6), max_size=30))
    reader = FrameReader(stream=True)
    out = _feed_in_pieces(reader, stream, cuts)
    assert [x for x in out if isinstance(x, bytes)] == frames
    errors = [x for x in out if isinstance(x, ProtocolError)]
    assert [e.reason for e in errors] == ["bad_magic"] * sum(1 for n in noise if n)  # one per run of noise
    assert reader.pending == 0


def test_one_byte_at_a_time(pool):
    reader = FrameReader(stream=True)
    stream = b"".join(pool)
    out = [x for i in range(len(stream)) for x in reader.feed(stream[i:i + 1])]
    assert out == pool


def test_a_partial_frame_waits_for_the_rest(pool):
    reader = FrameReader(stream=True)
    frame = pool[0]
    assert reader.feed(frame[:5]) == [] and reader.pending == 5
    assert reader.feed(frame[5:] + pool[1][:2]) == [frame] and reader.pending == 2
    assert reader.feed(pool[1][2:]) == [pool[1]] and reader.pending == 0


@pytest.mark.parametrize("where", [0, 1, 2, 5, -1])
def test_a_corrupted_frame_costs_that_frame_only(pool, where):
    """A flipped byte (in the header, the payload or the CRC): the reader resynchronises on the next frame."""
    bad = bytearray(pool[0])
    bad[where] ^= 0x5A
    after = pool[1:]
    out = FrameReader(stream=True).feed(bytes(bad) + b"".join(after))
    assert [x for x in out if isinstance(x, bytes)] == after
    assert all(isinstance(x, ProtocolError) for x in out[:len(out) - len(after)])


def test_the_frames_it_cuts_are_what_the_decoder_accepts(pool):
    dec = Decoder()
    frames = FrameReader(stream=True).feed(b"\x55\x00" + b"".join(pool) + b"\x01")
    msgs = [dec.decode(f) for f in frames if isinstance(f, bytes)]
    assert len(msgs) == len(pool) and dec.accepted == len(pool) and not dec.rejected


def test_a_datagram_of_several_frames_gives_each(pool):
    reader = FrameReader(stream=False)
    assert reader.feed(b"".join(pool[:3])) == pool[:3] and reader.pending == 0


@pytest.mark.parametrize("datagram, reason", [(b"\x00" * 30, "bad_magic"), (b"\xfd\x20", "truncated"),
                                              (b"\xfd\x09\x00\x00", "truncated")])
def test_a_datagram_that_is_no_whole_frame_goes_to_the_decoder_as_it_is(pool, datagram, reason):
    """UDP never joins datagrams: what is left of one is handed on whole, the Decoder names it, nothing waits."""
    reader = FrameReader(stream=False)
    out = reader.feed(pool[0] + datagram)
    assert out == [pool[0], datagram] and reader.pending == 0
    dec = Decoder()
    assert dec.try_decode(out[1]) is None and set(dec.rejected) == {reason}
