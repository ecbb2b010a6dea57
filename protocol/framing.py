"""MAVLink 2 frames out of what a link delivers (pure: no I/O).

A UDP datagram holds whole frames, one or several.  A TCP or serial read holds any piece of a byte stream:
a frame in pieces, several frames, a frame split across reads, noise between frames.  :class:`FrameReader`
cuts either into single frames for :meth:`protocol.codec.Decoder.decode`, which checks each as before.

On a stream a frame's start is only known by its magic byte, so the reader checks each candidate's CRC
itself and, when it fails, starts again one byte later (as every MAVLink parser does): one corrupted byte
costs one frame, not the rest of the connection.  What it drops is reported with the Decoder's reasons.
"""

from __future__ import annotations

from protocol.codec import MAVLINK_V2_MAGIC, check_frame, frame_length
from protocol.errors import ProtocolError


class FrameReader:
    """Feed it each read of one link; :meth:`feed` returns the frames (bytes) and what it had to drop
    (:class:`ProtocolError`: one per run of noise, one per failed candidate), in the order they came.

    ``stream = False`` (UDP): each read is one datagram of whole frames, cut by their headers; a piece that
    is not a whole frame goes to the Decoder as it is, which names it (truncated, bad magic), and ends the
    datagram.  ``stream = True`` (TCP, serial): bytes wait for the rest of their frame across reads.
    """

    def __init__(self, stream: bool) -> None:
        self.stream = bool(stream)
        self._pending = bytearray()
        self._in_noise = False  # the last byte dropped was noise: more of it in the next read is the same run

    @property
    def pending(self) -> int:
        """Bytes of a partial frame waiting for the rest (always 0 on datagrams)."""
        return len(self._pending)

    def feed(self, data: bytes | bytearray | memoryview) -> list[bytes | ProtocolError]:
        return self._stream(bytes(data)) if self.stream else _datagram(bytes(data))

    def _stream(self, data: bytes) -> list[bytes | ProtocolError]:
        buf = self._pending
        buf += data
        out: list[bytes | ProtocolError] = []
        while buf:
            start = buf.find(MAVLINK_V2_MAGIC)
            if start != 0:  # noise (or MAVLink 1, which is not accepted) before the next possible frame
                dropped = len(buf) if start < 0 else start
                if not self._in_noise:  # one rejection per run of noise, however the reads cut it
                    out.append(ProtocolError("bad_magic", "bytes before a frame"))
                self._in_noise = True
                del buf[:dropped]
                continue
            self._in_noise = False
            n = frame_length(buf)
            if n is None or len(buf) < n:
                break  # the rest of this frame comes with a later read
            reason = check_frame(buf[:n])
            if reason is None:
                out.append(bytes(buf[:n]))
                del buf[:n]
            else:  # not a frame after all (or a corrupted one): look for the next start one byte on
                out.append(ProtocolError(reason, "in a stream; resynchronised one byte on"))
                del buf[:1]
        return out


def _datagram(data: bytes) -> list[bytes | ProtocolError]:
    out: list[bytes | ProtocolError] = []
    pos = 0
    while pos < len(data):
        rest = data[pos:]
        n = frame_length(rest) if rest[0] == MAVLINK_V2_MAGIC else None
        if n is None or n > len(rest):
            out.append(rest)  # not a whole frame: the Decoder says why, and the datagram ends here
            break
        out.append(rest[:n])
        pos += n
    return out
