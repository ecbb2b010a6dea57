"""Binary (non-MAVLink) payloads: transition batches, policy weights, world snapshots, gossip batches.

Every payload starts with a 4-byte magic and a uint16 format version, all integers little endian, and
is checked completely on decode (exact length, dtypes, shapes, value ranges, size limits); any
violation raises ``ProtocolError`` (reasons ``bad_magic``, ``bad_version``, ``truncated``, ``too_long``,
``out_of_range``, ``non_finite``, ``malformed``).  Layouts are in docs/PROTOCOL.md.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass

import numpy as np

from core.observation import PAPER_DIM, quantise_rho
from protocol import constants as C
from protocol.errors import ProtocolError

FORMAT_VERSION = 1
OBS_DIM = PAPER_DIM  # the paper's state (54); a batch carries its own width (observation.kind = extended: 136)
MAX_OBS_DIM = 1024
MAX_TRANSITIONS = 65536  # per batch
MAX_POLICY_BYTES = 256 * 1024 * 1024
MAX_TENSORS = 256
MAX_STATE = 3  # world cell state codes 0..3 (see world/)
TENSOR_NAME_RE = re.compile(r"[A-Za-z0-9_.\-]{1,128}")

TRANSITIONS_MAGIC = b"ESTR"
POLICY_MAGIC = b"ESPW"
SNAPSHOT_MAGIC = b"ESSN"
GOSSIP_MAGIC = b"ESGB"
MAX_GOSSIP_FRAMES = 4096

# magic, version, obs_dim, drone_id, action dtype code, reserved, policy_version, count
_TR_HEAD = struct.Struct("<4sHHBBHII")
_ACTION_DTYPES = {1: np.dtype(np.uint8), 8: np.dtype("<i8")}
_ACTION_CODES = {np.dtype(np.uint8): 1, np.dtype(np.int64): 8}
# magic, version, reserved, policy_version, body length
_PW_HEAD = struct.Struct("<4sHHQQ")
# magic, version, grid, tick, n_drones, rho format (1 = uint16 in RHO_QUANTUM steps), reserved
_SN_HEAD = struct.Struct("<4sHHIHBB")
# magic, version, frame count, reports over the sender's bandwidth cap (not sent)
_GB_HEAD = struct.Struct("<4sHHH")
_LE_F4 = np.dtype("<f4")
_LE_U2 = np.dtype("<u2")


def _header(data, head: struct.Struct, magic: bytes) -> tuple:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ProtocolError("bad_type", f"payload must be bytes, got {type(data).__name__}")
    if len(data) < head.size:
        if len(data) >= 4 and bytes(data[:4]) != magic:
            raise ProtocolError("bad_magic", repr(bytes(data[:4])))
        raise ProtocolError("truncated", f"{len(data)} bytes < header {head.size}")
    fields = head.unpack_from(data, 0)
    if fields[0] != magic:
        raise ProtocolError("bad_magic", f"{fields[0]!r}, expected {magic!r}")
    if fields[1] != FORMAT_VERSION:
        raise ProtocolError("bad_version", f"format version {fields[1]}, expected {FORMAT_VERSION}")
    return fields


def _split(data: bytes, offset: int, sizes: tuple[int, ...]) -> list[memoryview]:
    """Consecutive views of ``sizes`` bytes each, starting at ``offset`` (lengths checked by the caller)."""
    buf, parts = memoryview(data), []
    for size in sizes:
        parts.append(buf[offset:offset + size])
        offset += size
    return parts


def _exact_length(data, want: int) -> None:
    if len(data) < want:
        raise ProtocolError("truncated", f"{len(data)} bytes, layout needs {want}")
    if len(data) > want:
        raise ProtocolError("too_long", f"{len(data)} bytes, layout needs {want}")


def _drone(drone_id) -> int:
    if isinstance(drone_id, bool) or not isinstance(drone_id, (int, np.integer)):
        raise ProtocolError("out_of_range", f"drone id {drone_id!r}")
    d = int(drone_id)
    if not C.DRONE_ID_MIN <= d <= C.DRONE_ID_MAX:
        raise ProtocolError("out_of_range", f"drone id {d} outside 1..250")
    return d


def _uint(value, bits: int, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= int(value) < (1 << bits):
        raise ProtocolError("out_of_range", f"{name} {value!r} does not fit uint{bits}")
    return int(value)


# ----------------------------------------------------------------------------------------- transitions


@dataclass
class Transitions:
    """A batch of B transitions of one drone: obs (B, 54) float32, action (B,) int64 or uint8 (0..8),
    reward (B,) float32, next_obs (B, 54) float32, done (B,) bool."""

    drone_id: int
    policy_version: int
    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    done: np.ndarray

    def __len__(self) -> int:
        return int(self.action.shape[0])


def _array(value, dtype: np.dtype, shape: tuple, name: str) -> np.ndarray:
    a = np.asarray(value)
    if a.dtype != dtype.newbyteorder("=") and a.dtype != dtype:
        raise ProtocolError("out_of_range", f"{name} has dtype {a.dtype}, expected {dtype}")
    if a.shape != shape:
        raise ProtocolError("out_of_range", f"{name} has shape {a.shape}, expected {shape}")
    return a


def encode_transitions(t: Transitions) -> bytes:
    """Layout: header ``<4sHHBBHII`` (magic ESTR, version, obs_dim (54 = the paper's), drone_id, action dtype
    code 1=uint8 8=int64, reserved 0, policy_version, count B), then obs, action, reward, next_obs, done (uint8 0/1)."""
    drone = _drone(t.drone_id)
    version = _uint(t.policy_version, 32, "policy_version")
    action = np.asarray(t.action)
    if action.ndim != 1:
        raise ProtocolError("out_of_range", f"action must be 1-d, got shape {action.shape}")
    b = action.shape[0]
    if not 0 < b <= MAX_TRANSITIONS:
        raise ProtocolError("out_of_range", f"batch size {b} outside 1..{MAX_TRANSITIONS}")
    code = _ACTION_CODES.get(action.dtype)
    if code is None:
        raise ProtocolError("out_of_range", f"action dtype {action.dtype} must be int64 or uint8")
    width = np.shape(t.obs)[-1] if np.ndim(t.obs) == 2 else OBS_DIM
    if not 0 < width <= MAX_OBS_DIM:
        raise ProtocolError("out_of_range", f"obs_dim {width} outside 1..{MAX_OBS_DIM}")
    obs = _array(t.obs, _LE_F4, (b, width), "obs")
    next_obs = _array(t.next_obs, _LE_F4, (b, width), "next_obs")
    reward = _array(t.reward, _LE_F4, (b,), "reward")
    done = _array(t.done, np.dtype(bool), (b,), "done")
    if int(action.min()) < 0 or int(action.max()) > C.MAX_MOVE:
        raise ProtocolError("out_of_range", f"actions must be in 0..{C.MAX_MOVE}")
    if not (np.isfinite(obs).all() and np.isfinite(next_obs).all() and np.isfinite(reward).all()):
        raise ProtocolError("non_finite", "obs, next_obs and reward must be finite")
    return b"".join((
        _TR_HEAD.pack(TRANSITIONS_MAGIC, FORMAT_VERSION, width, drone, code, 0, version, b),
        obs.astype(_LE_F4, copy=False).tobytes(), action.astype(_ACTION_DTYPES[code], copy=False).tobytes(),
        reward.astype(_LE_F4, copy=False).tobytes(), next_obs.astype(_LE_F4, copy=False).tobytes(),
        done.astype(np.uint8).tobytes()))


def decode_transitions(data: bytes | bytearray | memoryview) -> Transitions:
    _, _, obs_dim, drone, code, reserved, version, b = _header(data, _TR_HEAD, TRANSITIONS_MAGIC)
    if not 0 < obs_dim <= MAX_OBS_DIM:
        raise ProtocolError("out_of_range", f"obs_dim {obs_dim} outside 1..{MAX_OBS_DIM}")
    if code not in _ACTION_DTYPES or reserved != 0:
        raise ProtocolError("out_of_range", f"action dtype code {code} / reserved {reserved}")
    drone = _drone(drone)
    if not 0 < b <= MAX_TRANSITIONS:
        raise ProtocolError("out_of_range", f"batch size {b} outside 1..{MAX_TRANSITIONS}")
    adt = _ACTION_DTYPES[code]
    sizes = (b * obs_dim * 4, b * adt.itemsize, b * 4, b * obs_dim * 4, b)
    _exact_length(data, _TR_HEAD.size + sum(sizes))
    parts = _split(data, _TR_HEAD.size, sizes)
    obs = np.frombuffer(parts[0], dtype=_LE_F4).reshape(b, obs_dim).astype(np.float32)
    action = np.frombuffer(parts[1], dtype=adt).astype(adt.newbyteorder("="))
    reward = np.frombuffer(parts[2], dtype=_LE_F4).astype(np.float32)
    next_obs = np.frombuffer(parts[3], dtype=_LE_F4).reshape(b, obs_dim).astype(np.float32)
    done_raw = np.frombuffer(parts[4], dtype=np.uint8)
    if int(done_raw.max()) > 1:
        raise ProtocolError("out_of_range", "done bytes must be 0 or 1")
    if int(action.min()) < 0 or int(action.max()) > C.MAX_MOVE:
        raise ProtocolError("out_of_range", f"actions must be in 0..{C.MAX_MOVE}")
    if not (np.isfinite(obs).all() and np.isfinite(next_obs).all() and np.isfinite(reward).all()):
        raise ProtocolError("non_finite", "obs, next_obs and reward must be finite")
    return Transitions(drone, version, obs, action, reward, next_obs, done_raw.astype(bool))


# ----------------------------------------------------------------------------------------- policy


def encode_policy(version: int, tensors: dict[str, np.ndarray]) -> bytes:
    """Layout: header ``<4sHHQQ`` (magic ESPW, version, reserved 0, policy_version uint64, body length),
    then the body: safetensors bytes of named float32 tensors (at most 256, names [A-Za-z0-9_.-]{1,128})."""
    from safetensors.numpy import save

    version = _uint(version, 64, "policy version")
    checked = _check_tensors(tensors)
    try:
        body = save({k: np.ascontiguousarray(v) for k, v in checked.items()})
    except Exception as err:
        raise ProtocolError("malformed", f"safetensors: {err}") from None
    if len(body) > MAX_POLICY_BYTES:
        raise ProtocolError("too_long", f"{len(body)} bytes > {MAX_POLICY_BYTES}")
    return _PW_HEAD.pack(POLICY_MAGIC, FORMAT_VERSION, 0, version, len(body)) + body


def _check_tensors(tensors) -> dict[str, np.ndarray]:
    if not isinstance(tensors, dict) or not 0 < len(tensors) <= MAX_TENSORS:
        raise ProtocolError("out_of_range", f"policy needs 1..{MAX_TENSORS} named tensors")
    out = {}
    for name, value in tensors.items():
        if not isinstance(name, str) or not TENSOR_NAME_RE.fullmatch(name):
            raise ProtocolError("out_of_range", f"tensor name {str(name)[:40]!r} must match {TENSOR_NAME_RE.pattern}")
        if not isinstance(value, np.ndarray) or value.dtype != np.float32:
            raise ProtocolError("out_of_range", f"tensor {name!r} must be a float32 numpy array")
        if not np.isfinite(value).all():
            raise ProtocolError("non_finite", f"tensor {name!r} has non-finite values")
        out[name] = value
    return out


def decode_policy(data: bytes | bytearray | memoryview) -> tuple[int, dict[str, np.ndarray]]:
    """(policy version, {name: float32 array}) of an encode_policy payload."""
    from safetensors.numpy import load

    _, _, reserved, version, length = _header(data, _PW_HEAD, POLICY_MAGIC)
    if reserved != 0:
        raise ProtocolError("out_of_range", f"reserved {reserved}")
    if length > MAX_POLICY_BYTES:
        raise ProtocolError("too_long", f"body {length} bytes > {MAX_POLICY_BYTES}")
    _exact_length(data, _PW_HEAD.size + length)
    body = bytes(data[_PW_HEAD.size:])
    if len(body) < 8 or int.from_bytes(body[:8], "little") > len(body) - 8:
        raise ProtocolError("malformed", "safetensors header length exceeds the body")
    try:
        tensors = load(body)
    except Exception as err:  # safetensors.SafetensorError and friends
        raise ProtocolError("malformed", f"safetensors: {type(err).__name__}") from None
    return version, _check_tensors(dict(tensors))


# ----------------------------------------------------------------------------------------- snapshot


@dataclass
class Snapshot:
    """The world grid at one tick: state uint8 (N, N), rho_fire/rho_cov uint16 (N, N) in RHO_QUANTUM
    steps, seen bool (N, N), drone_id int64 (D,), drone_xy int64 (D, 2).  Arrays are [y, x]."""

    tick: int
    grid: int
    state: np.ndarray
    rho_fire: np.ndarray
    rho_cov: np.ndarray
    seen: np.ndarray
    drone_id: np.ndarray
    drone_xy: np.ndarray


def encode_snapshot(s: Snapshot) -> bytes:
    """Layout: header ``<4sHHIHBB`` (magic ESSN, version, grid N, tick, drones D, rho format 1, reserved),
    then state uint8 N*N, rho_fire uint16 N*N, rho_cov uint16 N*N, seen packed bits ceil(N*N/8)
    (little bit order), drone_id uint8 D, drone_xy uint16 D*2.  Float rho arrays are quantised."""
    n = _uint(s.grid, 16, "grid")
    if not C.GRID_MIN <= n <= C.GRID_MAX:
        raise ProtocolError("out_of_range", f"grid {n} outside {C.GRID_MIN}..{C.GRID_MAX}")
    tick = _uint(s.tick, 32, "tick")
    state = np.asarray(s.state)
    if state.shape != (n, n) or state.dtype != np.uint8 or int(state.max()) > MAX_STATE:
        raise ProtocolError("out_of_range", f"state must be uint8 ({n}, {n}) with codes 0..{MAX_STATE}")
    rhos = []
    for name in ("rho_fire", "rho_cov"):
        r = np.asarray(getattr(s, name))
        if r.shape != (n, n):
            raise ProtocolError("out_of_range", f"{name} must have shape ({n}, {n})")
        if r.dtype.kind == "f":
            if not np.isfinite(r).all():
                raise ProtocolError("non_finite", name)
            r = quantise_rho(r)
        elif r.dtype != np.uint16:
            raise ProtocolError("out_of_range", f"{name} must be float or uint16, got {r.dtype}")
        rhos.append(r.astype(_LE_U2, copy=False))
    seen = np.asarray(s.seen)
    if seen.shape != (n, n) or seen.dtype != bool:
        raise ProtocolError("out_of_range", f"seen must be bool ({n}, {n})")
    ids = np.asarray(s.drone_id)
    xy = np.asarray(s.drone_xy)
    d = ids.shape[0] if ids.ndim == 1 else -1
    if d < 0 or d > C.DRONE_ID_MAX or xy.shape != (d, 2):
        raise ProtocolError("out_of_range", "drone_id must be (D,) and drone_xy (D, 2), D <= 250")
    if d and (int(ids.min()) < 1 or int(ids.max()) > C.DRONE_ID_MAX or int(xy.min()) < 0 or int(xy.max()) >= n):
        raise ProtocolError("out_of_range", "drone ids 1..250 and positions inside the grid")
    return b"".join((
        _SN_HEAD.pack(SNAPSHOT_MAGIC, FORMAT_VERSION, n, tick, d, 1, 0), state.tobytes(),
        rhos[0].tobytes(), rhos[1].tobytes(), np.packbits(seen.reshape(-1), bitorder="little").tobytes(),
        ids.astype(np.uint8).tobytes(), xy.astype(_LE_U2).tobytes()))


def decode_snapshot(data: bytes | bytearray | memoryview) -> Snapshot:
    _, _, n, tick, d, fmt, reserved = _header(data, _SN_HEAD, SNAPSHOT_MAGIC)
    if not C.GRID_MIN <= n <= C.GRID_MAX or fmt != 1 or reserved != 0 or d > C.DRONE_ID_MAX:
        raise ProtocolError("out_of_range", f"grid {n}, rho format {fmt}, drones {d}")
    cells = n * n
    sizes = (cells, 2 * cells, 2 * cells, (cells + 7) // 8, d, 4 * d)
    _exact_length(data, _SN_HEAD.size + sum(sizes))
    parts = _split(data, _SN_HEAD.size, sizes)
    state = np.frombuffer(parts[0], dtype=np.uint8).reshape(n, n).copy()
    if int(state.max()) > MAX_STATE:
        raise ProtocolError("out_of_range", f"state codes above {MAX_STATE}")
    rho_fire = np.frombuffer(parts[1], dtype=_LE_U2).reshape(n, n).astype(np.uint16)
    rho_cov = np.frombuffer(parts[2], dtype=_LE_U2).reshape(n, n).astype(np.uint16)
    bits = np.frombuffer(parts[3], dtype=np.uint8)
    seen = np.unpackbits(bits, count=cells, bitorder="little").astype(bool).reshape(n, n)
    if cells % 8 and int(bits[-1]) >> (cells % 8):
        raise ProtocolError("out_of_range", "padding bits of seen are not zero")
    ids = np.frombuffer(parts[4], dtype=np.uint8).astype(np.int64)
    xy = np.frombuffer(parts[5], dtype=_LE_U2).reshape(d, 2).astype(np.int64)
    if d and (int(ids.min()) < 1 or int(ids.max()) > C.DRONE_ID_MAX or int(xy.max()) >= n):
        raise ProtocolError("out_of_range", "drone ids 1..250 and positions inside the grid")
    return Snapshot(tick, n, state, rho_fire, rho_cov, seen, ids, xy)


def encode_gossip_batch(frames: list[bytes], over_bandwidth: int = 0) -> bytes:
    """What a drone broadcasts in one tick (link.mode = gossip): its EMBER_MAP_GOSSIP frames, its own
    report first, and how many reports its bandwidth cap held back (receivers count them as dropped)."""
    if len(frames) > MAX_GOSSIP_FRAMES:
        raise ProtocolError("too_long", f"{len(frames)} gossip frames > {MAX_GOSSIP_FRAMES}")
    return _GB_HEAD.pack(GOSSIP_MAGIC, FORMAT_VERSION, len(frames), _uint(over_bandwidth, 16, "over_bandwidth")) + \
        b"".join(frames)


def decode_gossip_batch(data: bytes | bytearray | memoryview) -> tuple[list[bytes], int]:
    """(MAVLink frames, over_bandwidth) of a gossip batch; each frame still needs the codec's Decoder."""
    _, _, count, over = _header(data, _GB_HEAD, GOSSIP_MAGIC)
    frames, offset = [], _GB_HEAD.size
    for _ in range(count):
        if len(data) < offset + 3:
            raise ProtocolError("truncated", f"gossip frame {len(frames)} has no MAVLink 2 header")
        if data[offset] != 0xFD:
            raise ProtocolError("malformed", f"gossip frame {len(frames)} is not MAVLink 2")
        size = 12 + data[offset + 1] + (13 if data[offset + 2] & 1 else 0)
        if len(data) < offset + size:
            raise ProtocolError("truncated", f"gossip frame {len(frames)} needs {size} bytes")
        frames.append(bytes(data[offset:offset + size]))
        offset += size
    _exact_length(data, offset)
    return frames, over
