"""EMBER_OBSERVATION <-> one row of :class:`core.observation.Observations`, EMBER_ACTION helpers.

The observation frame is sent by the world on behalf of the drone's simulated autopilot, so its source
system is the drone id and :func:`decode_observation` takes ``drone_id`` from it.  Encoding is exact: a
decoded row equals the original row, with the dtypes core/observation.py documents (int64 scalars as
(1,) arrays, uint16 (1, 5, 5) patches, bool (1, 7, 7) masks, float32 reward, int64 (1, 8) N_new counts).
Values that do not fit the wire types (payload > 255, cooldown > 255, energy > 10000, ...) raise
ProtocolError("out_of_range").
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from core.observation import PATCH, WINDOW, Observations
from protocol import constants as C
from protocol.codec import Encoder, layout, mavlink
from protocol.errors import ProtocolError

_OBS_CLS = mavlink.MAVLink_ember_observation_message
_ACT_CLS = mavlink.MAVLink_ember_action_message
_CELLS = WINDOW * WINDOW
_I64 = np.int64



_OBS_LAY = layout(C.MSG_OBSERVATION)
_ACT_LAY = layout(C.MSG_ACTION)
_OBS_WIRE = ("seen", "burning", "drones", "tick", "reward", "x", "y", "grid", "rho_fire", "rho_cov", "energy",
             "payload", "cooldown", "mode", "n_new")
_ACT_WIRE = ("tick", "policy_version", "move", "drop")
# The fast packers below spell out MAVLink's wire order (fields sorted by type size); fail at import if
# emberswarm.xml changes it, rather than send garbage.
assert tuple(_OBS_CLS.fieldnames[i] for i in _OBS_LAY.wire_order) == _OBS_WIRE
assert tuple(_ACT_CLS.fieldnames[i] for i in _ACT_LAY.wire_order) == _ACT_WIRE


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


def _check(name: str, arr: np.ndarray, hi: int) -> None:
    if arr.size and (int(arr.min()) < 0 or int(arr.max()) > hi):
        raise ProtocolError("out_of_range", f"{name} outside 0..{hi}")


class _Rows:
    """The wire values of some rows of an Observations, checked and converted in bulk."""

    def __init__(self, obs: Observations, index) -> None:
        try:
            self.tick = int(obs.tick)
            self.grid = int(obs.grid)
            if not 0 <= self.tick <= 0xFFFFFFFF:
                raise ProtocolError("out_of_range", f"tick {self.tick} does not fit uint32")
            if not C.GRID_MIN <= self.grid <= C.GRID_MAX:
                raise ProtocolError("out_of_range", f"grid {self.grid} outside {C.GRID_MIN}..{C.GRID_MAX}")
            cols = {}
            for name, hi in (("drone_id", C.DRONE_ID_MAX), ("x", self.grid - 1), ("y", self.grid - 1),
                             ("payload", 255), ("energy", C.MAX_ENERGY), ("cooldown", 255),
                             ("mode", C.MAX_MODE)):
                a = np.asarray(getattr(obs, name)[index]).reshape(-1)
                _check(name, a, hi)
                cols[name] = a.tolist()
            if int(np.min(cols["drone_id"], initial=1)) < C.DRONE_ID_MIN:
                raise ProtocolError("out_of_range", "drone id 0")
            m = len(cols["x"])
            patches = []
            for name in ("rho_fire", "rho_cov"):
                a = np.asarray(getattr(obs, name)[index]).reshape(m, PATCH * PATCH)
                if a.dtype != np.uint16:
                    _check(name, a, 0xFFFF)
                patches.append(a.astype(np.uint16, copy=False).tolist())
            masks = []
            for name in ("seen", "burning", "drones"):
                a = np.asarray(getattr(obs, name)[index]).reshape(m, WINDOW, WINDOW).astype(bool, copy=False)
                masks.append(pack_masks(a))
            if any(v & _CENTRE for v in masks[2]):
                raise ProtocolError("out_of_range", "drones mask has the centre cell set")
            n_new = np.asarray(obs.n_new[index]).reshape(m, 8)
            _check("n_new", n_new, 255)
            reward = np.asarray(obs.reward[index], dtype=np.float32).reshape(m)
            if not np.isfinite(reward).all():
                raise ProtocolError("out_of_range", "reward is not finite")
        except ProtocolError:
            raise
        except (IndexError, TypeError, ValueError, OverflowError, AttributeError) as err:
            raise ProtocolError("out_of_range", f"observation rows: {type(err).__name__}: {err}") from None
        self.cols = cols
        self.rho_fire, self.rho_cov = patches
        self.seen, self.burning, self.drones = masks
        self.reward = reward.tolist()
        self.n_new = n_new.astype(np.uint8).tolist()
        self.m = m

    def payload(self, k: int) -> bytes:
        c = self.cols
        return _OBS_LAY.struct.pack(self.seen[k], self.burning[k], self.drones[k], self.tick, self.reward[k],
                                    c["x"][k], c["y"][k], self.grid, *self.rho_fire[k], *self.rho_cov[k],
                                    c["energy"][k], c["payload"][k], c["cooldown"][k], c["mode"][k],
                                    *self.n_new[k])

    def message(self, k: int):
        c = self.cols
        return _OBS_CLS(self.tick, c["x"][k], c["y"][k], self.grid, self.rho_fire[k], self.rho_cov[k],
                        self.seen[k], self.burning[k], self.drones[k], c["payload"][k], c["energy"][k],
                        c["cooldown"][k], c["mode"][k], self.reward[k], self.n_new[k])


_CENTRE = 1 << (3 * WINDOW + 3)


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
    return _frame_with(mav, rows, 0, rows.cols["drone_id"][0])


def encode_observations(obs: Observations, encoders: Mapping[int, Encoder]) -> list[bytes]:
    """Frames for every row of ``obs`` (checked and converted in bulk: the world's per-tick call);
    ``encoders[drone_id]`` is the Encoder of each drone."""
    rows = _Rows(obs, slice(None))
    out = []
    for k, drone in enumerate(rows.cols["drone_id"]):
        enc = encoders.get(drone)
        if enc is None:
            raise ProtocolError("sysid_mismatch", f"no encoder for drone {drone}")
        out.append(_frame_with(enc, rows, k, drone))
    return out


def decode_observation(msg) -> Observations:
    """The one-row Observations of a decoded EMBER_OBSERVATION (from :meth:`Decoder.decode`)."""
    if msg.get_msgId() != C.MSG_OBSERVATION:
        raise ProtocolError("unexpected_msg", f"{msg.get_type()} is not EMBER_OBSERVATION")
    masks = unpack_masks([msg.seen, msg.burning, msg.drones]).reshape(3, 1, WINDOW, WINDOW)
    rho = np.array(msg.rho_fire + msg.rho_cov, dtype=np.uint16).reshape(2, 1, PATCH, PATCH)
    ints = np.array([msg.get_srcSystem(), msg.x, msg.y, msg.payload, msg.energy, msg.cooldown, msg.mode],
                    dtype=_I64).reshape(7, 1)
    return Observations(
        tick=int(msg.tick), grid=int(msg.grid), drone_id=ints[0], x=ints[1], y=ints[2],
        rho_fire=rho[0], rho_cov=rho[1], seen=masks[0], burning=masks[1], drones=masks[2],
        payload=ints[3], energy=ints[4], cooldown=ints[5], mode=ints[6],
        reward=np.array([msg.reward], dtype=np.float32), n_new=np.array([msg.n_new], dtype=_I64))


class Action(NamedTuple):
    drone_id: int
    tick: int
    move: int
    drop: bool
    policy_version: int


def encode_action(tick: int, move: int, drop: bool | int, policy_version: int, mav: Encoder) -> bytes:
    """One EMBER_ACTION frame from a drone's Encoder (system id = drone id, component COMP_AGENT)."""
    tick, move, drop, policy_version = int(tick), int(move), int(drop), int(policy_version)
    if not 0 <= move <= C.MAX_MOVE or drop not in (0, 1):
        raise ProtocolError("out_of_range", f"move {move} / drop {drop}")
    if not 0 <= tick <= 0xFFFFFFFF or not 0 <= policy_version <= 0xFFFFFFFF:
        raise ProtocolError("out_of_range", "tick and policy_version must fit uint32")
    if isinstance(mav, Encoder):
        if not C.DRONE_ID_MIN <= mav.sysid <= C.DRONE_ID_MAX:
            raise ProtocolError("out_of_range", f"actions come from drone ids 1..250, not {mav.sysid}")
        return mav.frame(_ACT_LAY, _ACT_LAY.struct.pack(tick, policy_version, move, drop))
    return bytes(_ACT_CLS(tick, move, drop, policy_version).pack(mav))


def decode_action(msg) -> Action:
    """(drone_id, tick, move, drop, policy_version) of a decoded EMBER_ACTION."""
    if msg.get_msgId() != C.MSG_ACTION:
        raise ProtocolError("unexpected_msg", f"{msg.get_type()} is not EMBER_ACTION")
    return Action(msg.get_srcSystem(), int(msg.tick), int(msg.move), bool(msg.drop), int(msg.policy_version))
