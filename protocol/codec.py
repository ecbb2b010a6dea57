"""MAVLink 2 framing: :class:`Encoder` (one per source system) and :class:`Decoder` (strict, counting).

Everything a receiver may get from the network goes through :meth:`Decoder.decode`, which returns the
pymavlink message object (``get_type()``, ``to_dict()``, ``get_srcSystem()`` work) or raises
:class:`ProtocolError` -- never another exception type.  A frame must be exactly one MAVLink 2 frame:

* ``bad_type`` (not bytes), ``truncated``, ``too_long`` (trailing bytes, a second frame, or a payload
  longer than the message), ``bad_magic`` (not 0xFD; MAVLink 1 is not accepted), ``bad_flags`` (unknown
  incompatibility flags), ``unknown_msgid``, ``bad_crc``, ``malformed`` (anything else pymavlink rejects);
* ``unsigned``, ``bad_signature``, ``replay`` when signing is on (see :mod:`protocol.signing`);
* ``sysid_mismatch`` / ``compid_mismatch`` / ``unexpected_msg`` against what the caller expects;
* ``out_of_range`` for field values outside the documented ranges (see docs/PROTOCOL.md), including a
  source system that is not a drone id (1..250) on drone messages; ``tick_backwards`` when ``last_tick``
  is given and the message's tick is smaller.

Receivers count and carry on: ``Decoder.rejected`` is a ``collections.Counter`` by reason, and
:meth:`Decoder.try_decode` returns None instead of raising.
"""

from __future__ import annotations

import hashlib
import inspect
import struct
import threading
from collections import Counter, namedtuple
from collections.abc import Collection

import numpy as np

from protocol import constants as C
from protocol import dialect, specs
from protocol.errors import ProtocolError
from protocol.signing import SignatureChecker, SigningKey, as_key, timestamp_now

__all__ = ["ProtocolError", "Encoder", "Decoder", "decode", "mavlink", "validate_message",
           "MAVLINK_V2_MAGIC", "HEADER_LEN"]

mavlink = dialect.load()  # the generated module: mavlink.MAVLink_ember_action_message etc.

MAVLINK_V2_MAGIC = 0xFD
HEADER_LEN = 10
CRC_LEN = 2
SIGNED_FLAG = 0x01
SIGNATURE_LEN = 13  # link id, 48-bit timestamp, 48-bit signature
_MAP = mavlink.mavlink_map
_NUMPY_OF = {"uint8_t": "u1", "int8_t": "i1", "uint16_t": "<u2", "int16_t": "<i2", "uint32_t": "<u4",
             "int32_t": "<i4", "uint64_t": "<u8", "int64_t": "<i8", "float": "<f4", "double": "<f8"}
_HEADER = struct.Struct("<BBBBBBBHB")
_crc16 = mavlink.mcrf4xx if getattr(mavlink, "mcrf4xx", None) is not None else dialect.crc_x25


class Layout:
    """Wire layout of one message type, precomputed from the generated class (fast framing)."""

    __slots__ = ("cls", "msgid", "crc_extra", "struct", "size", "plan", "wire_order", "fields", "packing",
                 "flat", "defaults", "record")

    def __init__(self, cls) -> None:
        self.cls = cls
        self.msgid = cls.id
        self.crc_extra = bytes([cls.crc_extra])
        self.struct = cls.unpacker
        self.size = cls.unpacker.size
        lengths = cls.lengths
        tips = [sum(lengths[:o]) for o in range(len(lengths))]
        # declared field i lives at struct items tips[orders[i]] .. + lengths[orders[i]]
        self.plan = tuple((tips[o], lengths[o]) for o in cls.orders)
        # declared-field index of each wire position (pack values in this order)
        self.wire_order = tuple(sorted(range(len(cls.orders)), key=lambda i: cls.orders[i]))
        # the declared fields as a plain named tuple (Decoder.decode_fields)
        self.fields = namedtuple(cls.msgname, cls.fieldnames)
        # payload(): (declared index, is an array of numbers) of each wire position; char arrays are one
        # struct item ("50s"), other arrays as many as their length
        self.packing = tuple((i, lengths[cls.orders[i]] > 1) for i in self.wire_order)
        self.flat = not any(array for _, array in self.packing)
        # the generated constructor's defaults (MAVLink 2 extension fields), None where a value is required
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        self.defaults = tuple(None if p.default is inspect.Parameter.empty else p.default for p in params)
        # the payload as a numpy record (fields in wire order, packed, little-endian): the bytes of a row are the
        # bytes ``struct`` packs, so many payloads of one message are built as one array (Layout.payloads)
        self.record = np.dtype([(cls.fieldnames[i], _NUMPY_OF[cls.fieldtypes[i]] if cls.fieldtypes[i] != "char"
                                 else f"S{cls.array_lengths[cls.orders[i]]}",
                                 (cls.array_lengths[cls.orders[i]],)
                                 if cls.array_lengths[cls.orders[i]] and cls.fieldtypes[i] != "char" else ())
                                for i in self.wire_order])
        assert self.record.itemsize == self.size, cls.msgname

    def payloads(self, n: int, **columns) -> list[bytes]:
        """``n`` payloads at once, each field a column (a value for all, or one per payload; fields not given are
        0): byte for byte :meth:`payload` of each row.  The caller keeps the values in their wire types' ranges
        (numpy wraps what struct would refuse)."""
        rec = np.zeros(n, dtype=self.record)
        for name, column in columns.items():
            rec[name] = column
        raw, size = rec.tobytes(), self.size
        return [raw[k:k + size] for k in range(0, n * size, size)]

    def payload(self, values) -> bytes:
        """The payload of the declared field ``values`` (the XML's order, as the message class takes them;
        trailing fields that have defaults may be left out), packed in wire order: what the generated
        ``pack`` hands to the framing, without building the message object.  Raises struct.error for values
        that do not fit their wire type, TypeError for a missing one."""
        n = len(values)
        if n < len(self.defaults):
            missing = self.defaults[n:]
            if None in missing:
                name = self.cls.fieldnames[n + missing.index(None)]
                raise TypeError(f"{self.cls.msgname}: no value for {name!r}")
            values = (*values, *missing)
        if self.flat:
            return self.struct.pack(*map(values.__getitem__, self.wire_order))
        items = []
        for i, array in self.packing:
            if array:
                items.extend(values[i])
            else:
                items.append(values[i])
        return self.struct.pack(*items)


_LAYOUTS: dict[int, Layout] = {}


def layout(msgid: int) -> Layout:
    lay = _LAYOUTS.get(msgid)
    if lay is None:
        lay = _LAYOUTS[msgid] = Layout(_MAP[msgid])
    return lay


# The range checks of our own messages, from their specs (protocol.specs); common.xml messages have none.
CHECKED: dict[int, specs.MessageSpec] = {s.msgid: s for s in specs.SPECS}


def validate_message(msg, sysid: int, msgid: int | None = None) -> None:
    """Range checks of our custom messages (no-op for common.xml messages); raises ProtocolError.  ``msg``:
    a message object, or any object with its fields as attributes when ``msgid`` is given."""
    spec = CHECKED.get(msg.get_msgId() if msgid is None else msgid)
    if spec is not None:
        why = spec.error(msg, sysid)
        if why is not None:
            raise ProtocolError("out_of_range", why)


class Encoder:
    """Packs messages as one MAVLink source (system id, component id); optionally signs them.

    ``enc.mav`` is the pymavlink ``MAVLink`` object: build messages with ``enc.mav.ember_action_encode(...)``
    or the ``MAVLink_*_message`` classes, then ``enc.pack(msg)``.  Not thread safe (sequence numbers).
    """

    def __init__(self, sysid: int, compid: int = C.COMP_VEHICLE, *,
                 signing_key: SigningKey | bytes | None = None, link_id: int = 0) -> None:
        if not isinstance(sysid, int) or not 1 <= sysid <= 255:
            raise ProtocolError("out_of_range", f"system id {sysid!r} outside 1..255")
        if not isinstance(compid, int) or not 0 <= compid <= 255:
            raise ProtocolError("out_of_range", f"component id {compid!r} outside 0..255")
        if not isinstance(link_id, int) or not 0 <= link_id <= 255:
            raise ProtocolError("out_of_range", f"link id {link_id!r} outside 0..255")
        self.sysid = sysid
        self.compid = compid
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        key = as_key(signing_key)
        self.signed = key is not None
        if key is not None:
            self.mav.signing.secret_key = key.secret
            self.mav.signing.link_id = link_id
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = timestamp_now()

    def __repr__(self) -> str:
        return f"Encoder(sysid={self.sysid}, compid={self.compid}, signed={self.signed})"

    def pack(self, msg, validate: bool = True) -> bytes:
        """One MAVLink 2 frame.  ``validate`` applies the receiver's range checks first."""
        if validate:
            validate_message(msg, self.sysid)
        if self.signed:
            now = timestamp_now()
            if now > self.mav.signing.timestamp:
                self.mav.signing.timestamp = now
        try:
            frame = bytes(msg.pack(self.mav))
        except ProtocolError:
            raise
        except Exception as err:  # struct.error for values that do not fit their wire type
            raise ProtocolError("out_of_range", f"{msg.get_type()}: {err}") from None
        self.mav.seq = (self.mav.seq + 1) & 0xFF  # pymavlink counts it in MAVLink.send, which we do not call
        return frame

    def pack_fields(self, msgid: int, *values) -> bytes:
        """``pack(<message class of msgid>(*values))`` byte for byte, at about a quarter of its cost (the
        ground-station telemetry of a whole swarm goes through here): ``values`` are the declared fields in
        the XML's order (Layout.payload).  For common.xml messages only: our own messages keep their range
        checks, which need the message object (``pack``)."""
        if msgid in CHECKED:
            raise ValueError(f"message {msgid} has range checks of its own: build it and use pack()")
        lay = layout(msgid)
        try:
            payload = lay.payload(values)
        except struct.error as err:
            raise ProtocolError("out_of_range", f"{lay.cls.msgname}: {err}") from None
        return self.frame(lay, payload)

    def frame(self, lay: Layout, payload: bytes) -> bytes:
        """Fast framing of an already packed payload (``lay.struct.pack(...)`` in wire order).

        Byte for byte what pymavlink's ``msg.pack`` produces (trailing-zero truncation, header, CRC with
        crc_extra, signature block); shares the sequence number and signing clock with ``self.mav``.
        """
        body = payload.rstrip(b"\0") or payload[:1]
        mav = self.mav
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        msgid = lay.msgid
        head = _HEADER.pack(MAVLINK_V2_MAGIC, len(body), SIGNED_FLAG if self.signed else 0, 0, seq,
                            self.sysid, self.compid, msgid & 0xFFFF, msgid >> 16)
        out = head + body
        out += _crc16(out[1:] + lay.crc_extra, 0xFFFF).to_bytes(2, "little")
        if self.signed:
            sg = mav.signing
            ts = max(sg.timestamp, timestamp_now())
            out += bytes((sg.link_id,)) + ts.to_bytes(6, "little")
            sg.timestamp = ts + 1
            out += hashlib.sha256(sg.secret_key + out).digest()[:6]
        return out


def _reason_of_mavlink_error(err: Exception) -> str:
    text = str(err)
    if "CRC" in text:
        return "bad_crc"
    if "signature" in text:
        return "bad_signature"
    return "malformed"


class Decoder:
    """Strict decoding of single MAVLink 2 frames with one reused pymavlink parser and reject counters.

    ``signing_key`` switches signing on: unsigned frames, wrong signatures and replays are rejected.
    ``expected_sysid`` / ``allowed`` set defaults for :meth:`decode` (per call arguments override them).
    """

    def __init__(self, signing_key: SigningKey | bytes | None = None, *, expected_sysid: int | None = None,
                 allowed: Collection[int] | None = None, new_stream_max_age_s: float | None = 60.0,
                 reference: bool = False) -> None:
        self._mav = mavlink.MAVLink(None, srcSystem=C.SYSID_VIEWER, srcComponent=0)
        self._mav.robust_parsing = False
        key = as_key(signing_key)
        self.checker = None if key is None else SignatureChecker(key, new_stream_max_age_s)
        self.expected_sysid = expected_sysid
        self.allowed = None if allowed is None else frozenset(allowed)
        self.rejected: Counter[str] = Counter()
        self.accepted = 0
        self.reference = reference  # True: let pymavlink's MAVLink.decode do CRC and unpacking

    @property
    def signing(self) -> bool:
        return self.checker is not None

    def __repr__(self) -> str:
        return f"Decoder(signing={self.signing}, accepted={self.accepted}, rejected={dict(self.rejected)})"

    def decode(self, frame: bytes | bytearray | memoryview, *, expected_sysid: int | None = None,
               expected_compid: int | None = None, allowed: Collection[int] | None = None,
               last_tick: int | None = None):
        """The message of exactly one frame, or ProtocolError (counted in ``rejected``)."""
        buf, _, msg = self._counted(frame, expected_sysid, expected_compid, allowed, last_tick,
                                    self._reference_decode if self.reference else _fast_decode)
        if self.checker is not None:
            msg._signed = True
            msg._link_id = buf[-13]
        return msg

    def try_decode(self, frame, **kwargs):
        """Like :meth:`decode` but returns None for a rejected frame (still counted)."""
        try:
            return self.decode(frame, **kwargs)
        except ProtocolError:
            return None

    def decode_fields(self, frame: bytes | bytearray | memoryview, *, expected_sysid: int | None = None,
                      expected_compid: int | None = None, allowed: Collection[int] | None = None,
                      last_tick: int | None = None):
        """(msgid, source system, declared fields as a named tuple) of exactly one frame, or ProtocolError.

        The same checks and counters as :meth:`decode` (framing, CRC, signing, range checks, the same keyword
        arguments) without building pymavlink's message object: for a reader of a high-rate message that needs
        no ``get_type()`` or ``pack()`` (the recorder's drone cloud reads every EMBER_OBSERVATION, the world
        every EMBER_ACTION)."""
        buf, msgid, fields = self._counted(frame, expected_sysid, expected_compid, allowed, last_tick, _fast_fields)
        return msgid, buf[5], fields

    def _counted(self, *checked_args):
        """:meth:`_checked` with the accepted and rejected counters."""
        try:
            out = self._checked(*checked_args)
        except ProtocolError as err:
            self.rejected[err.reason] += 1
            raise
        except Exception as err:
            self.rejected["malformed"] += 1
            raise ProtocolError("malformed", type(err).__name__) from None
        self.accepted += 1
        return out

    def _reference_decode(self, buf: bytearray, mlen: int, flags: int, lay: Layout):
        """pymavlink's own ``MAVLink.decode`` (CRC and unpacking), for ``reference=True``."""
        try:
            msg = self._mav.decode(buf)
        except Exception as err:
            raise ProtocolError(_reason_of_mavlink_error(err), str(err)[:80]) from None
        if msg.get_msgId() != lay.msgid or msg.get_type() == "UNKNOWN":
            raise ProtocolError("unknown_msgid", str(lay.msgid))
        return msg

    def _checked(self, frame, expected_sysid, expected_compid, allowed, last_tick, build):
        """Every check of one frame, ``build`` (CRC and unpacking) making its message or fields; a sysid or
        allowed set not given is the decoder's own."""
        expected_sysid = self.expected_sysid if expected_sysid is None else expected_sysid
        allowed = self.allowed if allowed is None else allowed
        if not isinstance(frame, (bytes, bytearray, memoryview)):
            raise ProtocolError("bad_type", f"frame must be bytes, got {type(frame).__name__}")
        buf = bytearray(frame)
        msgid, mlen, flags, lay = frame_header(buf)
        msg = build(buf, mlen, flags, lay)
        if self.checker is not None:
            # after the CRC, so a corrupted frame is reported as bad_crc, before any state is used
            self.checker.check(buf)
        sysid = buf[5]
        if expected_sysid is not None and sysid != expected_sysid:
            raise ProtocolError("sysid_mismatch", f"system {sysid}, expected {expected_sysid}")
        if expected_compid is not None and buf[6] != expected_compid:
            raise ProtocolError("compid_mismatch", f"component {buf[6]}, expected {expected_compid}")
        if allowed is not None and msgid not in allowed:
            raise ProtocolError("unexpected_msg", f"{lay.cls.msgname} not allowed here")
        validate_message(msg, sysid, msgid)
        if last_tick is not None:
            tick = getattr(msg, "tick", None)
            if tick is not None and tick < last_tick:
                raise ProtocolError("tick_backwards", f"tick {tick} < last tick {last_tick}")
        return buf, msgid, msg


LENGTH_BYTES = 3  # magic, payload length, incompatibility flags: what a frame's length is read from


def frame_length(buf: bytes | bytearray) -> int | None:
    """The length of the MAVLink 2 frame that starts at ``buf[0]`` by its header (payload, CRC, signature), or
    None while fewer than LENGTH_BYTES have arrived; the magic byte is the caller's to check."""
    if len(buf) < LENGTH_BYTES:
        return None
    return HEADER_LEN + buf[1] + CRC_LEN + (SIGNATURE_LEN if buf[2] & SIGNED_FLAG else 0)


def frame_header(buf: bytes | bytearray) -> tuple[int, int, int, Layout]:
    """The header checks of exactly one MAVLink 2 frame: (msgid, payload length, flags, layout), or
    ProtocolError (truncated, too_long, bad_magic, bad_flags, unknown_msgid).  The one framer of the
    project: the Decoder and the recorder's up-link check (:func:`check_frame`) both use it."""
    n = len(buf)
    if n < HEADER_LEN + CRC_LEN:
        if n == 0 or buf[0] == MAVLINK_V2_MAGIC:
            raise ProtocolError("truncated", f"{n} bytes")
        raise ProtocolError("bad_magic", f"first byte {buf[0]:#04x}")
    if buf[0] != MAVLINK_V2_MAGIC:
        raise ProtocolError("bad_magic", f"first byte {buf[0]:#04x} (only MAVLink 2 is accepted)")
    mlen, flags = buf[1], buf[2]
    if flags & ~SIGNED_FLAG:
        raise ProtocolError("bad_flags", f"incompatibility flags {flags:#04x}")
    want = frame_length(buf)
    if n < want:
        raise ProtocolError("truncated", f"{n} bytes, header says {want}")
    if n > want:
        raise ProtocolError("too_long", f"{n} bytes, header says {want}")
    msgid = buf[7] | (buf[8] << 8) | (buf[9] << 16)
    if msgid not in _MAP:
        raise ProtocolError("unknown_msgid", str(msgid))
    lay = layout(msgid)
    if mlen > lay.size:
        raise ProtocolError("too_long", f"payload {mlen} > {lay.size} bytes, msgid {msgid}")
    return msgid, mlen, flags, lay


def frame_crc(buf: bytes | bytearray, mlen: int, lay: Layout) -> int:
    """The CRC of a frame that passed :func:`frame_header`, or ProtocolError("bad_crc")."""
    end = HEADER_LEN + mlen
    crc = buf[end] | (buf[end + 1] << 8)
    if _crc16(bytes(buf[1:end]) + lay.crc_extra, 0xFFFF) != crc:
        raise ProtocolError("bad_crc", f"msgid {lay.msgid}")
    return crc


def check_frame(frame: bytes | bytearray) -> str | None:
    """Framing and CRC of one MAVLink 2 frame without unpacking it: the rejection reason, or None."""
    try:
        _, mlen, _, lay = frame_header(frame)
        frame_crc(frame, mlen, lay)
    except ProtocolError as err:
        return err.reason
    return None


def _declared_fields(lay: Layout, payload: bytes, text: bool = False) -> list:
    """The declared fields of a full-size (zero padded) payload: char arrays as the bytes that pymavlink's
    decode hands its message class, or with ``text`` as the str the class makes of them."""
    t = lay.struct.unpack(payload)
    fields = []
    for tip, length in lay.plan:
        f = t[tip]
        if isinstance(f, bytes):
            fields.append(f.split(b"\0", 1)[0].decode("ascii", errors="replace") if text else f.rstrip(b"\0"))
        elif length == 1:
            fields.append(f)
        else:
            fields.append(list(t[tip:tip + length]))
    return fields


def message_from_payload(lay: Layout, payload: bytes):
    """The message object of a full-size (zero padded) payload, fields as pymavlink's decode gives them."""
    fields = _declared_fields(lay, payload)
    try:
        return lay.cls(*fields)
    except Exception as err:
        raise ProtocolError("malformed", f"{lay.cls.msgname}: {type(err).__name__}") from None


def _full_payload(buf: bytearray, mlen: int, lay: Layout) -> bytes:
    """The payload of a frame that passed :func:`frame_header`, its truncated trailing zeros put back."""
    payload = bytes(buf[HEADER_LEN:HEADER_LEN + mlen])
    return payload + bytes(lay.size - mlen) if mlen < lay.size else payload


def _fast_fields(buf: bytearray, mlen: int, flags: int, lay: Layout):
    frame_crc(buf, mlen, lay)
    return lay.fields._make(_declared_fields(lay, _full_payload(buf, mlen, lay), text=True))


def _fast_decode(buf: bytearray, mlen: int, flags: int, lay: Layout):
    """What pymavlink's ``MAVLink.decode`` does for a frame that passed :func:`frame_header`, with less
    overhead (same message object, attributes and header; the tests compare both on random frames)."""
    crc = frame_crc(buf, mlen, lay)
    end = HEADER_LEN + mlen
    m = message_from_payload(lay, _full_payload(buf, mlen, lay))
    m._signed = False
    m._msgbuf = buf
    m._payload = buf[6:end]
    m._crc = crc
    m._header = _MAVHeader(lay.msgid, flags, buf[3], mlen, buf[4], buf[5], buf[6])
    return m


_MAVHeader = mavlink.MAVLink_header
_default_decoder: Decoder | None = None
_default_lock = threading.Lock()


def default_decoder() -> Decoder:
    """A shared unsigned Decoder (its ``rejected`` counts every module-level :func:`decode` rejection)."""
    global _default_decoder
    if _default_decoder is None:
        with _default_lock:
            if _default_decoder is None:
                _default_decoder = Decoder()
    return _default_decoder


def decode(frame: bytes | bytearray | memoryview, *, expected_sysid: int | None = None,
           expected_compid: int | None = None, allowed: Collection[int] | None = None,
           last_tick: int | None = None):
    """Decode one unsigned-or-signed frame without signature checks; use a :class:`Decoder` for signing."""
    return default_decoder().decode(frame, expected_sysid=expected_sysid, expected_compid=expected_compid,
                                    allowed=allowed, last_tick=last_tick)
