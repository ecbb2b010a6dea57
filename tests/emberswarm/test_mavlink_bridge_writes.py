"""The bridge's writes: an interval's frames in whole-frame datagrams no larger than one MTU, or one write on a
stream, and a ground station's parser gets every frame back in order from them."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from nodes.bridge import DATAGRAM_BYTES, write_chunks
from protocol import constants as C
from protocol.codec import Decoder, Encoder, mavlink
from protocol.framing import FrameReader


def _frames(texts: list[str]) -> list[bytes]:
    enc = Encoder(7, C.COMP_VEHICLE)
    return [enc.pack_fields(mavlink.MAVLINK_MSG_ID_STATUSTEXT, mavlink.MAV_SEVERITY_INFO, t.encode(), 0, 0)
            for t in texts]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.text(st.characters(min_codepoint=33, max_codepoint=126), max_size=50), max_size=120),
       st.sampled_from([None, 60, 200, DATAGRAM_BYTES]))
def test_chunks_are_whole_frames_in_order_within_the_limit(texts, limit):
    frames = _frames(texts)
    chunks = write_chunks(frames, limit)
    assert b"".join(chunks) == b"".join(frames)
    if limit is None:
        assert len(chunks) == (1 if frames else 0)
        return
    for c in chunks:  # a frame longer than the limit goes alone
        assert len(c) <= limit or any(c == f for f in frames)
    reader, dec = FrameReader(stream=False), Decoder()
    got = [dec.decode(f).text for c in chunks for f in reader.feed(c)]
    assert got == texts


def test_pymavlink_parses_every_frame_of_one_datagram():
    frames = _frames([f"drone {i}" for i in range(30)])
    (datagram,) = write_chunks(frames, DATAGRAM_BYTES)
    mav = mavlink.MAVLink(None)
    msgs = mav.parse_buffer(datagram)
    assert [m.text for m in msgs] == [f"drone {i}" for i in range(30)]
