"""Rerun sink via replay: the .rrd verifies and holds the expected entities over the expected ticks."""

from __future__ import annotations

import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from recording.mcap_recorder import McapRecorder
from recording.replay import replay, wire_samples
from recording.synthetic import mission_frames

MISSION = "rr-test"
RERUN = str(Path(sys.executable).with_name("rerun"))


def rrd_ticks(path: Path) -> dict[str, set[int]]:
    """Entity path -> the ``tick`` values it has data at (read back with Rerun's own chunk API)."""
    out: dict[str, set[int]] = defaultdict(set)
    for ch in RrdReader(path).stream().to_chunks():
        if ch.is_static:
            out[ch.entity_path]  # noqa: B018 - present
            continue
        rb = ch.to_record_batch()
        if "tick" in rb.schema.names:
            out[ch.entity_path].update(v for v in rb.column("tick").to_pylist() if v is not None)
    return out


def verify(path: Path) -> None:
    r = subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def check_views(path: Path, ticks: int, snapshots: int) -> None:
    verify(path)
    t = rrd_ticks(path)
    assert t["/world/drones"] == set(range(ticks))
    assert t["/world/trails"] == set(range(ticks))
    assert len(t["/world/fire"]) == len(t["/world/rho_fire"]) == len(t["/world/rho_cov"]) == snapshots
    for name in ("burned", "payload_used", "seen_pct", "tick_rate", "dropped/viewer"):
        assert len(t[f"/metrics/{name}"]) >= ticks - 1, name
    assert t["/events"]
    store = RrdReader(path)
    assert store.blueprints(), "the default blueprint is in the file"


def record_synthetic(path: Path, view_max_px: int | None = None, **mission) -> Path:
    """A synthetic mission (recording.synthetic) recorded to ``path``, 10 ms between samples."""
    rec = McapRecorder(path, MISSION) if view_max_px is None else McapRecorder(path, MISSION, view_max_px=view_max_px)
    for i, (k, d) in enumerate(mission_frames(MISSION, **mission)):
        rec.handle(k, d, 1_700_000_000_000_000_000 + i * 10_000_000)
    rec.close()
    return path


@pytest.fixture
def recording(tmp_path) -> Path:
    return record_synthetic(tmp_path / "m.mcap", drones=3, ticks=12, grid=24, snapshot_every=4)


def test_replay_save_verifies_and_holds_views(recording, tmp_path):
    assert sum(1 for _ in wire_samples(recording)) == len(list(mission_frames(MISSION, drones=3, ticks=12, grid=24,
                                                                              snapshot_every=4)))
    out = tmp_path / "replay.rrd"
    stats = replay(recording, save=out)
    assert stats["ticks"] == 12 and stats["last_tick"] == 11
    check_views(out, ticks=12, snapshots=4)  # ticks 0, 4, 8 and the last (11)


def test_replay_cli_save(recording, tmp_path):
    out = tmp_path / "cli.rrd"
    r = subprocess.run([sys.executable, "-m", "emberswarm.cli", "replay", str(recording), "--save", str(out)],
                       capture_output=True, text=True, timeout=120, cwd=Path(__file__).resolve().parents[2])
    assert r.returncode == 0, r.stderr
    check_views(out, ticks=12, snapshots=4)


def test_plain_rerun_reads_foxglove_views(recording, tmp_path):
    """What `rerun FILE.mcap` shows: Rerun's own MCAP loader decodes the Foxglove channels."""
    out = tmp_path / "plain.rrd"
    r = subprocess.run([RERUN, "mcap", "convert", str(recording), "-o", str(out)], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    verify(out)
    cols: dict[str, set[str]] = defaultdict(set)
    for ch in RrdReader(out).stream().to_chunks():
        cols[ch.entity_path].update(ch.to_record_batch().schema.names)
    for topic in ("/world/fire", "/world/rho_fire", "/world/rho_cov", "/world/seen"):
        assert "Image:buffer" in cols[topic], topic
    assert "Points3D:positions" in cols["/drones"] and "Points3D:colors" in cols["/drones"]
    assert "TextLog:text" in cols["/events"]


def _last_row(rb, name: str) -> list:
    """The last non-null row of a component column (a list of instances)."""
    return [v for v in rb.column(name).to_pylist() if v][-1]


def _last(rb, name: str):
    """The single instance in the last non-null row of a component column."""
    return _last_row(rb, name)[0]


@pytest.mark.parametrize("grid, view_max_px", [(24, 512), (25, 10)])  # full size; reduced 3 x 3 with padding
def test_plain_rerun_puts_drones_and_images_in_one_frame_tree_that_projects_each_drone_onto_its_cell(
        tmp_path, grid, view_max_px):
    """`rerun mcap convert` (Rerun's own loader) of a recording: every image and both drone clouds are in
    frames whose parents, read back from the converted Transform3D and Pinhole, lead to one root
    ``world``; and a drone at cell (x, y), taken through that transform and pinhole, lands on the
    north-up pixel of its cell in the (possibly reduced) image."""
    import numpy as np

    path = record_synthetic(tmp_path / "m.mcap", view_max_px=view_max_px, drones=4, ticks=7, grid=grid,
                            snapshot_every=3)
    out = tmp_path / "plain.rrd"
    r = subprocess.run([RERUN, "mcap", "convert", str(path), "-o", str(out)], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    frame_of, parent, tf, pinhole, size, drones = {}, {}, {}, {}, {}, {}
    for ch in RrdReader(out).stream().to_chunks():
        rb, e = ch.to_record_batch(), ch.entity_path
        names = set(rb.schema.names)
        if "CoordinateFrame:frame" in names:
            frame_of[e] = _last(rb, "CoordinateFrame:frame")
        if "Transform3D:child_frame" in names:
            child = _last(rb, "Transform3D:child_frame")
            parent[child] = _last(rb, "Transform3D:parent_frame")
            tf[child] = (np.array(_last(rb, "Transform3D:translation")), _last(rb, "Transform3D:quaternion"))
        if "Pinhole:child_frame" in names:
            child = _last(rb, "Pinhole:child_frame")
            parent[child] = _last(rb, "Pinhole:parent_frame")
            pinhole[child] = np.array(_last(rb, "Pinhole:image_from_camera")).reshape(3, 3).T  # column-major
        if "Image:format" in names:
            fmt = _last(rb, "Image:format")
            size[e] = (fmt["width"], fmt["height"])
        if "Points3D:positions" in names:
            drones[e] = np.array(_last_row(rb, "Points3D:positions"))

    def root(frame: str) -> str:
        for _ in range(10):
            if frame not in parent:
                return frame
            frame = parent[frame]
        raise AssertionError(f"frame loop at {frame}")

    images = ("/world/fire", "/world/rho_fire", "/world/rho_cov", "/world/seen")
    for entity in (*images, "/drones", "/world/fire/drones"):
        assert root(frame_of[entity]) == "world", (entity, frame_of[entity], parent)
    assert frame_of["/drones"] == frame_of["/world/fire/drones"] == "world"

    plane = frame_of["/world/fire"]
    k = -(-grid // view_max_px) if grid > view_max_px else 1
    w = -(-grid // k)
    assert size["/world/fire"] == (w, w)
    camera = parent[plane]
    t, (qx, qy, qz, qw) = tf[camera]
    assert parent[camera] == "world"
    rot = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                    [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                    [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])
    pts = drones["/world/fire/drones"]
    cam = (pts - t) @ rot  # world -> camera: R^T (p - t), row vectors
    assert np.all(cam[:, 2] > 0), "the drones are in front of the camera"
    uv = (cam @ pinhole[plane].T)
    u, v = uv[:, 0] / uv[:, 2], uv[:, 1] / uv[:, 2]
    cells = np.floor(pts[:, :2]).astype(int)
    assert np.array_equal(np.floor(u).astype(int), cells[:, 0] // k)
    assert np.array_equal(np.floor(v).astype(int), w - 1 - cells[:, 1] // k)


def test_drones_are_sized_to_the_grid_and_heat_maps_have_a_fixed_value_range(tmp_path):
    """At 300 x 300 the drone markers are 3 cells wide (0.6 before: hard to see), and each heat map carries
    its colour-map range, 0 to its maximum (an all-zero field: 0 to 1), instead of the viewer's guess."""
    import numpy as np

    from recording.rerun_sink import drone_radius, heat_range

    assert drone_radius(300) == 3.0 and drone_radius(24) == 0.6 and drone_radius(None) == 0.6
    assert heat_range(np.zeros((4, 4), np.uint16)) == (0.0, 1.0)
    assert heat_range(np.array([[0, 7], [1234, 3]], np.uint16)) == (0.0, 1234.0)
    path = record_synthetic(tmp_path / "m.mcap", drones=3, ticks=6, grid=300, snapshot_every=3)
    replay(path, save=tmp_path / "r.rrd")
    radii, ranges = [], []
    for ch in RrdReader(tmp_path / "r.rrd").stream().to_chunks():
        rb = ch.to_record_batch()
        if ch.entity_path == "/world/drones" and "Points2D:radii" in rb.schema.names:
            radii += [r for rs in rb.column("Points2D:radii").to_pylist() if rs for r in rs]
        if ch.entity_path == "/world/rho_fire" and "DepthImage:depth_range" in rb.schema.names:
            ranges += [tuple(r[0]) for r in rb.column("DepthImage:depth_range").to_pylist() if r]
    assert radii and set(radii) == {3.0}
    assert ranges and all(lo == 0.0 and hi >= 1.0 for lo, hi in ranges)
