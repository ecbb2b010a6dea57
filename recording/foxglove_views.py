"""Decoded views of the wire in well-known schemas (Foxglove protobuf), plus EmberSwarm's metrics message.

Conventions (docs/RECORDING.md): images are north-up (image row 0 = grid row N-1), one pixel per cell;
the foxglove.Grid copy is row-major with row = y (north), column = x (east), cell size 1 m in frame
``world`` (cell units, not metres); drone points are at cell centres (x + 0.5, y + 0.5, 0) in ``world``.
The images are in frame ``map_camera``: a virtual camera looking straight down at the grid, whose
FrameTransform (parent ``world``) and CameraCalibration make every point at z = 0 land on the pixel of its
cell.  Viewers that resolve frames (Rerun 0.41's MCAP loader, Foxglove) can then draw the drones, which
are in ``world``, on the images, and the images and the drones form one frame tree rooted at ``world``.
Grids wider than ``VIEW_MAX_PX`` cells are reduced by ``k`` = ceil(N / VIEW_MAX_PX) for the images and the
Grid (one pixel / Grid cell per k x k block, cell size k): the views are what a screen shows, and at
1000 x 1000 the full-size copies cost the recorder more than every drone message together.  The raw
snapshot channel keeps every cell.
"""

from __future__ import annotations

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.timestamp_pb2 import Timestamp

from core.actions import MODE_NAMES
from core.cells import CELL_NAMES
from protocol.payloads import Snapshot

FRAME = "world"
CAMERA_FRAME = "map_camera"
VIEW_MAX_PX = 512  # widest view image / Grid, in pixels (cells); 0 = always full size

# colours of the fire states (index = state code) and of the drone modes (index = EMBER_MODE)
CELL_COLORS = np.array([(40, 40, 40), (46, 139, 57), (255, 90, 0), (120, 60, 60)], dtype=np.uint8)
MODE_COLORS = np.array([(60, 160, 255), (255, 220, 0), (200, 120, 255), (255, 40, 40), (80, 230, 160)], dtype=np.uint8)
assert len(CELL_COLORS) == len(CELL_NAMES) and len(MODE_COLORS) == len(MODE_NAMES)


def _inferno_lut() -> np.ndarray:
    try:
        from matplotlib import colormaps

        return (colormaps["inferno"](np.linspace(0, 1, 256))[:, :3] * 255).astype(np.uint8)
    except Exception:  # pragma: no cover - matplotlib missing: a plain black-red-yellow ramp
        t = np.linspace(0, 1, 256)
        return (np.stack([np.clip(2 * t, 0, 1), np.clip(2 * t - 1, 0, 1), np.zeros_like(t)], 1) * 255).astype(
            np.uint8)


HEAT_LUT = _inferno_lut()


def timestamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def north_up(a: np.ndarray) -> np.ndarray:
    """[y, x] grid -> image rows (row 0 = northmost)."""
    return np.ascontiguousarray(a[::-1])


def heat_range(rho: np.ndarray) -> tuple[float, float]:
    """Colour-map range of a pheromone image (raw uint16 steps): 0 to its maximum, at least 1, so an
    all-zero field is the colormap's low end in every viewer (Rerun's native and web viewers each guess
    another range from the data when none is given)."""
    return 0.0, float(max(int(rho.max()), 1))


def heat_rgb(rho: np.ndarray, scale: float | None = None) -> np.ndarray:
    """uint16 pheromone steps -> rgb8 heat map, 0 .. ``scale`` (default: :func:`heat_range`)."""
    top = float(scale) if scale else heat_range(rho)[1]
    idx = np.clip(rho.astype(np.float32) * (255.0 / top), 0, 255).astype(np.uint8)
    return HEAT_LUT[idx]


def _raw_image(rgb_or_mono: np.ndarray, ns: int, encoding: str) -> bytes:
    h, w = rgb_or_mono.shape[:2]
    channels = 1 if rgb_or_mono.ndim == 2 else rgb_or_mono.shape[2]
    return RawImage(timestamp=timestamp(ns), frame_id=CAMERA_FRAME, width=w, height=h, encoding=encoding,
                    step=w * channels * rgb_or_mono.dtype.itemsize,
                    data=np.ascontiguousarray(rgb_or_mono).tobytes()).SerializeToString()


def reduction(n: int, max_px: int = VIEW_MAX_PX) -> int:
    """Cells per view pixel (per side) for an ``n`` x ``n`` grid: 1 up to ``max_px``, then ceil(n / max_px)."""
    return 1 if max_px <= 0 or n <= max_px else -(-n // max_px)


def block_max(a: np.ndarray, k: int) -> np.ndarray:
    """Maximum of each k x k block of a [y, x] grid (the last blocks padded with 0): a burning cell, a
    pheromone peak or a seen cell stays visible however small."""
    if k == 1:
        return a
    h, w = a.shape
    if h % k or w % k:
        padded = np.zeros((-(-h // k) * k, -(-w // k) * k), dtype=a.dtype)
        padded[:h, :w] = a
        a = padded
    # k*k strided maxima: several times faster than reshape(...).max(axis=(1, 3)) for the small k used here
    out = a[0::k, 0::k].copy()
    for i in range(k):
        for j in range(k):
            if i or j:
                np.maximum(out, a[i::k, j::k], out=out)
    return out


# A block shows its most telling state: burning over burned over vegetation over empty.  _STATE_RANK maps a
# state code to its rank, and is its own inverse (it swaps burning and burned).
_STATE_RANK = np.array([CELL_NAMES.index(n) for n in ("empty", "vegetation", "burned", "burning")], dtype=np.uint8)
assert np.array_equal(_STATE_RANK[_STATE_RANK], np.arange(len(CELL_NAMES)))


def reduced(s: Snapshot, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """state, rho_fire, rho_cov, seen of a snapshot, each reduced k x k (:func:`block_max`)."""
    if k == 1:
        return s.state, s.rho_fire, s.rho_cov, s.seen
    state = _STATE_RANK[block_max(_STATE_RANK[s.state], k)]
    return state, block_max(s.rho_fire, k), block_max(s.rho_cov, k), block_max(np.asarray(s.seen, np.uint8), k)


def snapshot_views(s: Snapshot, ns: int, max_px: int = VIEW_MAX_PX) -> tuple[dict[str, bytes], bytes]:
    """The image views and the Grid view of one snapshot, its grid reduced once for both to at most ``max_px``
    pixels (cells) per side.

    Images (foxglove.RawImage): fire (rgb8, colour-mapped states), rho_fire and rho_cov (rgb8 heat maps),
    seen (mono8, 255 = seen).  Grid (foxglove.Grid): per cell state (uint8), rho_fire, rho_cov (uint16,
    0.001 steps), seen; each Grid cell is k x k world cells (cell size k)."""
    k = reduction(s.grid, max_px)
    cells = reduced(s, k)
    return _images(cells, ns), _grid(cells, k, ns)


def map_camera(n: int, k: int, ns: int) -> tuple[bytes, bytes]:
    """foxglove.FrameTransform ``world`` -> ``map_camera`` and the camera's foxglove.CameraCalibration, for
    the images of an ``n`` x ``n`` grid reduced ``k`` x k (``w`` = ceil(n / k) pixels per side).

    The camera hangs ``n`` cells above the grid's centre, looking down (rotated 180 degrees about x: image
    +x = east, +y = south, +z = down, the optical frame Foxglove and Rerun expect).  With focal length
    n / k pixels a point (x, y, 0) projects to u = x / k, v = w - y / k: the north-up pixel of its cell,
    the last block's padding included (see :func:`block_max`).
    """
    w = -(-n // k)
    height = float(n)
    tf = FrameTransform(timestamp=timestamp(ns), parent_frame_id=FRAME, child_frame_id=CAMERA_FRAME)
    tf.translation.x = tf.translation.y = n / 2
    tf.translation.z = height
    tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = 1.0, 0.0, 0.0, 0.0
    f, cx, cy = height / k, n / (2 * k), w - n / (2 * k)
    cal = CameraCalibration(timestamp=timestamp(ns), frame_id=CAMERA_FRAME, width=w, height=w,
                            K=[f, 0, cx, 0, f, cy, 0, 0, 1], R=[1, 0, 0, 0, 1, 0, 0, 0, 1],
                            P=[f, 0, cx, 0, 0, f, cy, 0, 0, 0, 1, 0])
    return tf.SerializeToString(), cal.SerializeToString()


def _images(cells: tuple[np.ndarray, ...], ns: int) -> dict[str, bytes]:
    state, rho_fire, rho_cov, seen = cells
    return {
        "fire": _raw_image(CELL_COLORS[north_up(state)], ns, "rgb8"),
        "rho_fire": _raw_image(heat_rgb(north_up(rho_fire)), ns, "rgb8"),
        "rho_cov": _raw_image(heat_rgb(north_up(rho_cov)), ns, "rgb8"),
        "seen": _raw_image((north_up(seen) > 0).astype(np.uint8) * 255, ns, "mono8"),
    }


_F = PackedElementField
_GRID_DTYPE = np.dtype([("state", "u1"), ("rho_fire", "<u2"), ("rho_cov", "<u2"), ("seen", "u1")])
_GRID_FIELDS = [_F(name="state", offset=0, type=_F.UINT8), _F(name="rho_fire", offset=1, type=_F.UINT16),
                _F(name="rho_cov", offset=3, type=_F.UINT16), _F(name="seen", offset=5, type=_F.UINT8)]


def _grid(cells: tuple[np.ndarray, ...], k: int, ns: int) -> bytes:
    state, rho_fire, rho_cov, seen = cells
    grid = np.empty(state.shape, dtype=_GRID_DTYPE)
    grid["state"], grid["rho_fire"], grid["rho_cov"], grid["seen"] = state, rho_fire, rho_cov, seen
    n = state.shape[1]
    g = Grid(timestamp=timestamp(ns), frame_id=FRAME, column_count=n, row_stride=n * _GRID_DTYPE.itemsize,
             cell_stride=_GRID_DTYPE.itemsize, fields=_GRID_FIELDS, data=grid.tobytes())
    g.cell_size.x = g.cell_size.y = float(k)
    g.pose.position.SetInParent()
    g.pose.orientation.w = 1.0
    return g.SerializeToString()


_POINT_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("id", "<u2"), ("mode", "u1"), ("payload", "u1"),
                         ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")])
_POINT_FIELDS = [_F(name="x", offset=0, type=_F.FLOAT32), _F(name="y", offset=4, type=_F.FLOAT32),
                 _F(name="z", offset=8, type=_F.FLOAT32), _F(name="id", offset=12, type=_F.UINT16),
                 _F(name="mode", offset=14, type=_F.UINT8), _F(name="payload", offset=15, type=_F.UINT8),
                 _F(name="red", offset=16, type=_F.UINT8), _F(name="green", offset=17, type=_F.UINT8),
                 _F(name="blue", offset=18, type=_F.UINT8), _F(name="alpha", offset=19, type=_F.UINT8)]


def drones_cloud(ids, xs, ys, modes, payloads, ns: int) -> bytes:
    """foxglove.PointCloud of the drones: position (cell centre, z = 0) and fields id, mode, payload, rgba."""
    pts = np.zeros(len(ids), dtype=_POINT_DTYPE)
    pts["x"] = np.asarray(xs, dtype=np.float32) + 0.5
    pts["y"] = np.asarray(ys, dtype=np.float32) + 0.5
    pts["id"], pts["mode"] = ids, modes
    pts["payload"] = np.clip(np.asarray(payloads), 0, 255)
    rgb = MODE_COLORS[np.clip(np.asarray(modes, dtype=np.int64), 0, len(MODE_COLORS) - 1)]
    pts["red"], pts["green"], pts["blue"], pts["alpha"] = rgb[:, 0], rgb[:, 1], rgb[:, 2], 255
    pc = PointCloud(timestamp=timestamp(ns), frame_id=FRAME, point_stride=_POINT_DTYPE.itemsize,
                    fields=_POINT_FIELDS, data=pts.tobytes())
    pc.pose.position.SetInParent()
    pc.pose.orientation.w = 1.0
    return pc.SerializeToString()


# MAVLink severity (0 emergency .. 7 debug) -> foxglove.Log level
_LEVEL = {0: Log.FATAL, 1: Log.FATAL, 2: Log.ERROR, 3: Log.ERROR, 4: Log.WARNING, 5: Log.INFO, 6: Log.INFO,
          7: Log.DEBUG}


def log(ns: int, severity: int, text: str, name: str) -> bytes:
    return Log(timestamp=timestamp(ns), level=_LEVEL.get(severity, Log.UNKNOWN), message=text,
               name=name).SerializeToString()


# ---------------------------------------------------------------------------------------- metrics message
METRICS_FIELDS = (
    ("tick", "uint32"), ("ticks", "uint32"), ("burning", "uint32"), ("burned", "uint32"), ("payload_used", "uint32"),
    ("seen_fraction", "double"), ("drones", "uint32"), ("ticks_per_s", "double"), ("missed", "uint32"),
    ("late", "uint32"), ("rejected", "uint32"), ("lost", "uint32"), ("policy_version", "uint64"),
    ("recorder_messages", "uint64"), ("recorder_rejected", "uint64"), ("recorder_dropped", "uint64"),
)
_PB_TYPES = {"uint32": descriptor_pb2.FieldDescriptorProto.TYPE_UINT32,
             "uint64": descriptor_pb2.FieldDescriptorProto.TYPE_UINT64,
             "double": descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE}
METRICS_NAME = "emberswarm.Metrics"


def metrics_file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """``emberswarm/metrics.proto``: one message per world tick, the world's status plus recorder counters."""
    fd = descriptor_pb2.FileDescriptorProto(name="emberswarm/metrics.proto", package="emberswarm", syntax="proto3")
    msg = fd.message_type.add(name="Metrics")
    msg.field.add(name="timestamp", number=1, type=descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE,
                  type_name=".google.protobuf.Timestamp", label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
    for i, (name, typ) in enumerate(METRICS_FIELDS, start=2):
        msg.field.add(name=name, number=i, type=_PB_TYPES[typ],
                      label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
    fd.dependency.append("google/protobuf/timestamp.proto")
    return fd


def _build_metrics_class():
    pool = descriptor_pool.DescriptorPool()
    ts_fd = descriptor_pb2.FileDescriptorProto()
    Timestamp.DESCRIPTOR.file.CopyToProto(ts_fd)
    pool.Add(ts_fd)
    pool.Add(metrics_file_descriptor())
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(METRICS_NAME))


Metrics = _build_metrics_class()


def metrics_schema() -> bytes:
    """The FileDescriptorSet of the Metrics message, METRICS_NAME (with google/protobuf/timestamp.proto)."""
    fds = descriptor_pb2.FileDescriptorSet()
    Timestamp.DESCRIPTOR.file.CopyToProto(fds.file.add())
    fds.file.add().CopyFrom(metrics_file_descriptor())
    return fds.SerializeToString()


def metrics(ns: int, status: dict, recorder: dict) -> bytes:
    m = Metrics()
    m.timestamp.seconds, m.timestamp.nanos = ns // 1_000_000_000, ns % 1_000_000_000
    values = {**status, "payload_used": status.get("payload", 0), "seen_fraction": status.get("seen", 0.0),
              **recorder}
    for name, typ in METRICS_FIELDS:
        v = values.get(name)
        if isinstance(v, bool) or v is None or not isinstance(v, (int, float)):
            continue
        if typ == "double":
            setattr(m, name, float(v))
        elif v >= 0:
            setattr(m, name, int(v))
    return m.SerializeToString()


def schema_of(message_class) -> bytes:
    """FileDescriptorSet bytes of a generated protobuf class and its dependencies (MCAP protobuf schema)."""
    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(fd) -> None:
        for dep in fd.dependencies:
            if dep.name not in seen:
                seen.add(dep.name)
                add(dep)
        fd.CopyToProto(fds.file.add())

    add(message_class.DESCRIPTOR.file)
    return fds.SerializeToString()
