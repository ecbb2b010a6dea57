"""EMBER_OBSERVATION <-> one row of :class:`core.observation.Observations`, EMBER_ACTION helpers.

The observation frame is sent by the world on behalf of the drone's simulated autopilot, so its source
system is the drone id and :func:`decode_observation` takes ``drone_id`` from it.  Encoding is exact: a
decoded row equals the original row, with the dtypes core/observation.py documents (int64 scalars as
(1,) arrays, uint16 (1, 5, 5) patches, bool (1, 7, 7) masks, float32 reward, int64 (1, 8) N_new counts).
Values that do not fit the wire types (payload > 255, cooldown > 255, energy > 10000, ...) raise
ProtocolError("out_of_range").
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Mapping, Sequence

import numpy as np

from core.observation import WINDOW, Observations
from protocol import constants as C
from protocol import specs
from protocol.codec import Encoder, layout, message_from_payload
from protocol.errors import ProtocolError
from protocol.messages import frame

_CELLS = WINDOW * WINDOW
_OBS = specs.BY_NAME["EMBER_OBSERVATION"]
_ACT = specs.BY_NAME["EMBER_ACTION"]
_OBS_LAY = layout(C.MSG_OBSERVATION)
_ACT_LAY = layout(C.MSG_ACTION)
_OBS_DTYPE = _OBS_LAY.record
assert set(_OBS.rows) == set(_OBS_LAY.cls.fieldnames), "every EMBER_OBSERVATION field needs its Row in protocol.specs"


def pack_masks(masks: np.ndarray) -> list[int]:
    """(M, 7, 7) bool windows -> M uint64 bit fields: bit row*7+col (row = dy+3, col = dx+3), the wire's
    layout of EMBER_OBSERVATION's masks and EMBER_MAP_GOSSIP's burning cells."""
    masks = np.asarray(masks, dtype=bool)
    m = masks.shape[0]
    bits = np.zeros((m, 8), dtype=np.uint8)
    bits[:, :7] = np.packbits(masks.reshape(m, _CELLS), axis=1, bitorder="little")
    return bits.view("<u8").ravel().tolist()


def unpack_masks(bits) -> np.ndarray:
    """M uint64 bit fields -> (M, 7, 7) bool windows; a bit above 48 is out of range."""
    b = np.asarray(bits, dtype=np.uint64).reshape(-1)
    if (b >> np.uint64(_CELLS)).any():
        raise ProtocolError("out_of_range", "mask uses bits above 48")
    raw = b.astype("<u8").view(np.uint8).reshape(-1, 8)
    return np.unpackbits(raw, axis=1, count=_CELLS, bitorder="little").astype(bool).reshape(-1, WINDOW, WINDOW)


def pack_mask(mask: np.ndarray) -> int:
    """One (7, 7) bool window as its bit field (pack_masks)."""
    return pack_masks(np.asarray(mask)[None])[0]


def unpack_mask(bits: int) -> np.ndarray:
    """The (7, 7) bool window of one bit field (unpack_masks)."""
    return unpack_masks([bits])[0]


def _type_range(name: str) -> tuple[int, int] | None:
    """The range of an integer field's wire type (None for a float)."""
    base = _OBS_DTYPE[name].base
    if base.kind not in "iu":
        return None
    info = np.iinfo(base)
    return int(info.min), int(info.max)


def _column(obs: Observations, row: specs.Row, index, m: int) -> np.ndarray:
    """One field's wire values for the rows ``index`` of ``obs`` (masks packed into bit fields)."""
    value = getattr(obs, row.attr)
    if row.per_message:
        return np.full(m, int(value), dtype=np.int64)
    a = np.asarray(value[index])
    if row.mask:
        return np.asarray(pack_masks(a.reshape(m, WINDOW, WINDOW)), dtype=np.uint64)
    return a.reshape(m, -1) if row.shape else a.reshape(m)


class _Rows:
    """The wire payloads of some rows of an Observations, checked and converted in bulk: each field's column
    (protocol.specs' Row), its wire type's range and its checks, then one numpy record per row."""

    def __init__(self, obs: Observations, index) -> None:
        cls = _OBS_LAY.cls
        try:
            drone_id = np.asarray(getattr(obs, _OBS.source_row)[index]).reshape(-1)
            m = len(drone_id)
            cols = {name: _column(obs, _OBS.rows[name], index, m) for name in cls.fieldnames}
        except (IndexError, TypeError, ValueError, OverflowError, AttributeError) as err:
            raise ProtocolError("out_of_range", f"observation rows: {type(err).__name__}: {err}") from None
        for sysid in (drone_id.min(), drone_id.max()) if m else ():  # the spec's sender rule, on every row
            why = _OBS.source_error(int(sysid))
            if why is not None:
                raise ProtocolError("out_of_range", why)
        for name in cls.fieldnames:
            if _OBS_DTYPE[name].base.kind == "f":  # checked as sent: a float64 may overflow float32
                cols[name] = cols[name].astype(_OBS_DTYPE[name].base)
            values = cols[name]
            limits = _type_range(name)
            if m and limits is not None and values.size and (values.min() < limits[0] or values.max() > limits[1]):
                raise ProtocolError("out_of_range", f"{name} outside {limits[0]}..{limits[1]}")
            for check in _OBS.checks.get(name, ()):
                bad = check.rows(values, cols)
                if bad.any():
                    k = int(np.flatnonzero(bad.reshape(m, -1).any(axis=1))[0])
                    first = values[k].tolist() if values.ndim > 1 else values[k].item()
                    raise ProtocolError("out_of_range", check.error(name, first, _RowView(cols, k)))
        self.drone_id = drone_id.tolist()
        self.payloads = _OBS_LAY.payloads(m, **cols)
        self.m = m

    def payload(self, k: int) -> bytes:
        return self.payloads[k]

    def message(self, k: int):
        return message_from_payload(_OBS_LAY, self.payloads[k])


class _RowView:
    """Row ``k`` of the columns, read as a message's attributes (a check's message names the value)."""

    def __init__(self, cols: dict, k: int) -> None:
        self._cols, self._k = cols, k

    def __getattr__(self, name: str):
        return self._cols[name][self._k].item()


def observation_message(obs: Observations, row: int):
    """The EMBER_OBSERVATION message object of row ``row`` (not yet packed), range checked."""
    return _Rows(obs, [row]).message(0)


def _frame_with(mav, rows: _Rows, k: int, drone: int) -> bytes:
    if isinstance(mav, Encoder):
        if mav.sysid != drone:
            raise ProtocolError("sysid_mismatch", f"encoder system {mav.sysid} for drone {drone}")
        return mav.frame(_OBS_LAY, rows.payload(k))
    if getattr(mav, "srcSystem", None) != drone:
        raise ProtocolError("sysid_mismatch", f"MAVLink srcSystem is not drone {drone}")
    return bytes(rows.message(k).pack(mav))


def encode_observation(obs: Observations, row: int, mav: Encoder) -> bytes:
    """One EMBER_OBSERVATION frame for drone ``obs.drone_id[row]``; ``mav`` is that drone's Encoder
    (system id = drone id, component COMP_VEHICLE), or a pymavlink MAVLink object with that srcSystem."""
    rows = _Rows(obs, [row])
    return _frame_with(mav, rows, 0, rows.drone_id[0])


def encode_observations(obs: Observations, encoders: Mapping[int, Encoder]) -> list[bytes]:
    """Frames for every row of ``obs`` (checked and converted in bulk: the world's per-tick call);
    ``encoders[drone_id]`` is the Encoder of each drone."""
    rows = _Rows(obs, slice(None))
    out = []
    for k, drone in enumerate(rows.drone_id):
        enc = encoders.get(drone)
        if enc is None:
            raise ProtocolError("sysid_mismatch", f"no encoder for drone {drone}")
        out.append(_frame_with(enc, rows, k, drone))
    return out


# decode_observations' groups: the bit fields unpacked in one call, the per-message scalars, and the other fields
# by (dtype, row shape), each group one array (the cost of a numpy call counts more than its arithmetic here)
_MASKS = tuple((name, row.attr) for name, row in _OBS.rows.items() if row.mask)
_SCALARS = tuple((name, row.attr) for name, row in _OBS.rows.items() if row.per_message)
_GROUPS: dict[tuple, list[tuple[str, str]]] = {}
for _name, _row in _OBS.rows.items():
    if not _row.mask and not _row.per_message:
        _GROUPS.setdefault((np.dtype(_row.dtype), _row.shape), []).append((_name, _row.attr))
_GROUPS_FLAT = tuple((dtype, shape, tuple(n for n, _ in fields), tuple(a for _, a in fields))
                     for (dtype, shape), fields in _GROUPS.items())
_MASK_NAMES = tuple(name for name, _ in _MASKS)


def decode_observation(msg) -> Observations:
    """The one-row Observations of a decoded EMBER_OBSERVATION (from :meth:`Decoder.decode`): each field
    into its array (protocol.specs' Row), the source system into ``drone_id``."""
    return decode_observations([msg])


def decode_observations(msgs: Sequence) -> Observations:
    """The Observations of decoded EMBER_OBSERVATIONs of one tick, a row each in their order: what joining
    their :func:`decode_observation` rows (Observations.concat) gives, with one numpy call per field group
    for all of them (a drone process decodes its K drones' observations of a tick at once).  The per-message
    scalars (tick, grid) are the first message's, as in Observations.concat."""
    for msg in msgs:
        if msg.get_msgId() != C.MSG_OBSERVATION:
            raise ProtocolError("unexpected_msg", f"{msg.get_type()} is not EMBER_OBSERVATION")
    return observations_from_fields([msg.get_srcSystem() for msg in msgs], msgs)


def observations_from_fields(drone_ids: Sequence[int], msgs: Sequence) -> Observations:
    """:func:`decode_observations` of EMBER_OBSERVATIONs' fields (anything with them as attributes, e.g. what
    Decoder.decode_fields gives) from the systems ``drone_ids``."""
    if not msgs:
        raise ValueError("decoding observations needs at least one message")
    k = len(msgs)
    arrays = {_OBS.source_row: np.array(drone_ids, dtype=np.int64).reshape(k)}
    for name, attr in _SCALARS:
        arrays[attr] = int(getattr(msgs[0], name))
    masks = unpack_masks([getattr(msg, name) for name in _MASK_NAMES for msg in msgs])
    for j, (_, attr) in enumerate(_MASKS):
        arrays[attr] = masks[j * k:(j + 1) * k]
    for dtype, shape, names, attrs in _GROUPS_FLAT:
        # (fields, messages, *row shape): each field's rows one contiguous block, as concat gives them
        group = np.array([[getattr(msg, name) for msg in msgs] for name in names], dtype=dtype)
        group = group.reshape(len(names), k, *shape)
        for j, attr in enumerate(attrs):
            arrays[attr] = group[j]
    return Observations(**arrays)


# (drone_id, then EMBER_ACTION's fields in the XML's order)
Action = namedtuple("Action", ("drone_id", *_ACT_LAY.cls.fieldnames))


def encode_action(tick: int, move: int, drop: bool | int, policy_version: int, mav: Encoder) -> bytes:
    """One EMBER_ACTION frame from a drone's Encoder (system id = drone id, component COMP_AGENT), or from
    a pymavlink MAVLink object with that srcSystem; checked against its spec (protocol.specs)."""
    return frame(mav, _ACT.name, tick=int(tick), move=int(move), drop=int(drop), policy_version=int(policy_version))


def decode_action(msg) -> Action:
    """(drone_id, tick, move, drop, policy_version) of a decoded EMBER_ACTION, each field as its Row's type."""
    if msg.get_msgId() != C.MSG_ACTION:
        raise ProtocolError("unexpected_msg", f"{msg.get_type()} is not EMBER_ACTION")
    return action_from_fields(msg.get_srcSystem(), msg)


def action_from_fields(drone_id: int, fields) -> Action:
    """:func:`decode_action` of an EMBER_ACTION's fields (anything with them as attributes, e.g. what
    Decoder.decode_fields gives) from system ``drone_id``."""
    return Action(drone_id, *(convert(getattr(fields, name)) for name, convert in _ACT_FIELDS))


# each EMBER_ACTION field as the Python type of its Row's dtype (drop: a bool)
_ACT_FIELDS = tuple((name, type(np.dtype(_ACT.rows[name].dtype).type(0).item()))
                    for name in _ACT_LAY.cls.fieldnames)
