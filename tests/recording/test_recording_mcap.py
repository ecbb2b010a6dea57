"""MCAP recorder in-process: channels, schemas (MAVLink XML, protobuf), metadata, recover."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from protocol import keys
from recording import foxglove_views as fv
from recording.mcap_recorder import (
    ATTACHMENT_PREFIX,
    MAVLINK_ENCODING,
    MAVLINK_SCHEMA_ENCODING,
    TOPIC_EVENTS,
    McapRecorder,
    add_views,
    recover,
)
from recording.synthetic import mission_frames

MISSION = "rec-test"


def _record(path: Path, frames, **kw) -> McapRecorder:
    rec = McapRecorder(path, MISSION, **kw)
    base = 1_700_000_000_000_000_000
    for i, (k, d) in enumerate(frames):
        rec.handle(k, d, base + i * 1_000_000)
    rec.close()
    return rec


def _mavgen_from_file(path: Path, tmp: Path):
    """Generate a pymavlink module from the schema XML and the include attachments stored in the file."""
    from pymavlink.generator import mavgen

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = [s for s in summary.schemas.values() if s.encoding == MAVLINK_SCHEMA_ENCODING]
        assert len(schemas) == 1
        (tmp / f"{schemas[0].name}.xml").write_bytes(schemas[0].data)
        names = []
        for att in reader.iter_attachments():
            assert att.name.startswith(ATTACHMENT_PREFIX)
            (tmp / att.name[len(ATTACHMENT_PREFIX):]).write_bytes(att.data)
            names.append(att.name)
    assert sorted(names) == sorted(ATTACHMENT_PREFIX + n for n in ("common.xml", "standard.xml", "minimal.xml"))
    out = tmp / "from_file.py"
    # run in a child: mavgen prints a lot, and the module must not come from this repo's protocol/
    subprocess.run([sys.executable, "-c",
                    "import sys; from pymavlink.generator import mavgen; "
                    "o = mavgen.Opts(sys.argv[1], wire_protocol='2.0', language='Python3'); "
                    "sys.exit(0 if mavgen.mavgen(o, [sys.argv[2]]) is not False else 1)",
                    str(out), str(tmp / f"{schemas[0].name}.xml")], check=True, capture_output=True, timeout=120)
    del mavgen
    spec = importlib.util.spec_from_file_location("emberswarm_from_mcap", out)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_channels_hold_every_message_and_decode_standalone(tmp_path):
    frames = list(mission_frames(MISSION, drones=3, ticks=8, grid=16, snapshot_every=4))
    published = Counter(k for k, _ in frames)
    path = tmp_path / "m.mcap"
    _record(path, frames)

    got: Counter[str] = Counter()
    raw: list[tuple[str, bytes]] = []
    decoded: Counter[str] = Counter()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for ch in summary.channels.values():
            if ch.topic.startswith("ember/"):
                assert ch.metadata["zenoh_key"] == ch.topic
        for schema, channel, _message, obj in reader.iter_decoded_messages(
                topics=[c.topic for c in summary.channels.values() if c.message_encoding == "protobuf"]):
            decoded[channel.topic] += 1
            assert schema.encoding == "protobuf"
            assert obj.ByteSize() > 0
        for schema, channel, message in reader.iter_messages():
            if channel.topic.startswith("ember/"):
                got[channel.topic] += 1
                raw.append((channel.topic, message.data))
                assert message.publish_time > 0 and message.log_time > 0
                if channel.message_encoding == MAVLINK_ENCODING:
                    assert schema.encoding == MAVLINK_SCHEMA_ENCODING
                elif channel.topic.endswith("/snapshot"):
                    assert channel.message_encoding == "emberswarm-snapshot-v1"
                    assert channel.metadata["format_version"] == "1" and message.data[:4] == b"ESSN"
                elif channel.topic.endswith("/status"):
                    assert channel.message_encoding == "json"
                    json.loads(message.data)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert got == published
    # payloads are byte for byte what was sent, in order per channel
    for k in published:
        assert [d for kk, d in raw if kk == k] == [d for kk, d in frames if kk == k]
    assert decoded["/world/fire"] == decoded["/world/grid"] == published[f"ember/{MISSION}/world/snapshot"]
    assert decoded["/drones"] == decoded["/world/fire/drones"] == 8
    # the image camera's frames with every snapshot (the synthetic mission sends no world config)
    assert decoded["/tf"] == decoded["/world/camera"] == decoded["/world/fire"]
    assert decoded["/metrics"] == published[f"ember/{MISSION}/world/status"]
    assert decoded["/events"] == published[f"ember/{MISSION}/world/events"]
    m = meta["emberswarm"]
    assert m["mission"] == MISSION and len(m["dialect_sha256"]) == 64 and int(m["start_time_ns"]) > 0
    assert m["package_version"] and m["protocol_version"] == "1"


def test_mavlink_frames_decode_with_module_generated_from_file(tmp_path):
    frames = list(mission_frames(MISSION, drones=2, ticks=4, grid=16, snapshot_every=0, status=False))
    path = tmp_path / "m.mcap"
    _record(path, frames, views=False)
    mod = _mavgen_from_file(path, tmp_path)
    mav = mod.MAVLink(None, srcSystem=253, srcComponent=0)
    n = 0
    types = Counter()
    with open(path, "rb") as f:
        for _s, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding != MAVLINK_ENCODING:
                continue
            msg = mav.decode(bytearray(message.data))
            assert msg.get_type() != "BAD_DATA"
            types[msg.get_type()] += 1
            n += 1
    assert n == sum(1 for k, _ in frames if not k.endswith("snapshot"))
    assert types["EMBER_OBSERVATION"] == 8 and types["EMBER_ACTION"] == 8 and types["EMBER_TICK"] == 4


def test_rejected_frames_are_logged(tmp_path):
    frames = list(mission_frames(MISSION, drones=1, ticks=2, grid=16, snapshot_every=0, status=False, events=False))
    bad_up = bytearray(frames[-1][1])
    bad_up[-1] ^= 0xFF
    frames += [(f"ember/{MISSION}/drone/1/up", bytes(bad_up)), (f"ember/{MISSION}/drone/1/down", b"\xfd\x01"),
               (f"ember/{MISSION}/world/snapshot", b"ESSN-garbage"), (f"ember/{MISSION}/world/status", b"{")]
    rec = _record(tmp_path / "m.mcap", frames)
    assert rec.counts["/rejected"] == 4
    assert rec.wire.rejected == Counter({"bad_crc": 1, "truncated": 2, "bad_json": 1})


@pytest.mark.parametrize("cut", [0.35, 0.8])
def test_recover_truncated_file(tmp_path, cut):
    frames = list(mission_frames(MISSION, drones=3, ticks=30, grid=16, snapshot_every=5))
    path = tmp_path / "full.mcap"
    rec = McapRecorder(path, MISSION, chunk_size=4096)  # many chunks
    rec._file.flush()
    base = path.stat().st_size  # header, dialect attachments (~600 kB), metadata
    for i, (k, d) in enumerate(frames):
        rec.handle(k, d, 1_700_000_000_000_000_000 + i)
    rec.writer.flush()
    written = rec.messages
    size = path.stat().st_size  # everything before finish() (no summary yet)
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(path.read_bytes()[:base + int((size - base) * cut)])
    rec.close()
    fixed = tmp_path / "fixed.mcap"
    res = recover(broken, fixed)
    assert res["error"] is not None
    assert 0 < res["messages"] < written
    with open(fixed, "rb") as f:  # a valid file: the seeking reader needs the summary
        reader = make_reader(f)
        s = reader.get_summary()
        assert s is not None and s.statistics.message_count == res["messages"]
        assert sum(1 for _ in reader.iter_messages()) == res["messages"]
        assert {m.name for m in reader.iter_metadata()} == {"emberswarm"}
    # a complete file recovers to the same message count
    res2 = recover(path, tmp_path / "again.mcap")
    assert res2["error"] is None and res2["messages"] == rec.messages


def _snapshot(n: int, tick: int = 7):
    import numpy as np

    from protocol.payloads import Snapshot

    state = np.ones((n, n), np.uint8)  # vegetation
    state[n - 1, 0] = 2  # one burning cell in the north-west corner ...
    state[0, n - 1] = 3  # ... and one burned cell in the south-east corner
    rho_fire = np.zeros((n, n), np.uint16)
    rho_fire[n // 2, n // 2 + 1] = 900
    seen = np.zeros((n, n), bool)
    seen[1, 1] = True
    return Snapshot(tick, n, state, rho_fire, np.zeros((n, n), np.uint16), seen, np.array([1]), np.array([[3, 4]]))


@pytest.mark.parametrize(("grid", "max_px", "k"), [(1000, 512, 2), (1000, 300, 4), (301, 100, 4), (300, 512, 1),
                                                   (1000, 0, 1)])
def test_large_grids_are_block_reduced_in_the_views_and_keep_every_cell_raw(tmp_path, grid, max_px, k):
    """Views of a grid wider than view_max_px show k x k cells per pixel (block maximum, burning shown over
    burned), Grid cell size k; a single burning cell stays visible; the raw snapshot keeps every cell."""
    import numpy as np

    from protocol import keys
    from protocol.payloads import decode_snapshot, encode_snapshot
    from recording.foxglove_views import CELL_COLORS

    snap = _snapshot(grid)
    raw = encode_snapshot(snap)
    path = tmp_path / "big.mcap"
    _record(path, [(keys.world_snapshot(MISSION), raw)], view_max_px=max_px)
    side = -(-grid // k)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        views = {ch.topic: obj for _s, ch, _m, obj in reader.iter_decoded_messages(
            topics=["/world/fire", "/world/rho_fire", "/world/seen", "/world/grid"])}
        raws = [m.data for _s, ch, m in reader.iter_messages(topics=[keys.world_snapshot(MISSION)])]
    assert raws == [raw] and np.array_equal(decode_snapshot(raws[0]).state, snap.state)
    fire = views["/world/fire"]
    assert (fire.width, fire.height, fire.step) == (side, side, 3 * side)
    img = np.frombuffer(fire.data, np.uint8).reshape(side, side, 3)  # north-up: row 0 = northmost cells
    assert tuple(img[0, 0]) == tuple(CELL_COLORS[2])  # the burning cell, in its block
    assert tuple(img[side - 1, side - 1]) == tuple(CELL_COLORS[3])
    assert (img == CELL_COLORS[1]).all(axis=2).sum() == side * side - 2  # every other block: vegetation
    heat = np.frombuffer(views["/world/rho_fire"].data, np.uint8).reshape(side, side, 3)
    hot = np.argwhere(heat.sum(axis=2) == heat.sum(axis=2).max())
    assert hot.tolist() == [[side - 1 - (grid // 2) // k, (grid // 2 + 1) // k]]
    seen = np.frombuffer(views["/world/seen"].data, np.uint8).reshape(side, side)
    assert np.argwhere(seen == 255).tolist() == [[side - 1 - 1 // k, 1 // k]]
    g = views["/world/grid"]
    assert g.column_count == side and g.cell_size.x == g.cell_size.y == float(k)
    assert len(g.data) == side * g.row_stride
    cells = np.frombuffer(g.data, np.uint8).reshape(side, side, 6)  # row = y (south first)
    assert cells[side - 1, 0, 0] == 2 and cells[0, side - 1, 0] == 3
    assert int((cells[..., 0] == 1).sum()) == side ** 2 - 2


def test_record_rejects_a_negative_view_size():
    r = subprocess.run([sys.executable, "-m", "emberswarm.cli", "record", "--out", "x.mcap", "--view-max-px", "-3"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "argument --view-max-px: must be an integer >= 0" in r.stderr and "'-3'" in r.stderr
    with pytest.raises(ValueError, match="view_max_px must be an integer >= 0.*-1"):
        McapRecorder(Path("/nonexistent/never.mcap"), MISSION, view_max_px=-1)


def test_bench_record_reports_the_views_cost_full_size_and_reduced():
    from emberswarm.bench.recording import _snapshot_views

    rows = _snapshot_views(grids=(1000,), repeats=1)
    assert [(r["grid"], r["view_max_px"], r["k"]) for r in rows] == [(1000, 0, 1), (1000, 512, 2)]
    assert all(r["cpu_ms"] > 0 for r in rows)
    # 4 images (3 rgb8 + 1 mono8) and a 6-byte-per-cell Grid: 16 B per pixel, a quarter of the pixels at k = 2
    assert rows[0]["view_MB"] == pytest.approx(16.0, abs=0.01) and rows[1]["view_MB"] == pytest.approx(4.0, abs=0.01)


def _messages(path: Path) -> tuple[dict[str, list[tuple[int, int, bytes]]], dict[str, dict]]:
    """(topic -> [(log time, publish time, data)] in file order, metadata by name)."""
    out: dict[str, list[tuple[int, int, bytes]]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _s, ch, m in reader.iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append((m.log_time, m.publish_time, m.data))
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return out, meta


def test_views_added_after_the_recording_equal_the_views_recorded_live(tmp_path):
    """record --views-after (the default of `run`) writes the file a live recording with views writes."""
    config = json.dumps({"config": {"world": {"grid": 24}}}).encode()
    frames = [(keys.world_config(MISSION), config),
              *mission_frames(MISSION, drones=4, ticks=12, grid=24, snapshot_every=5)]
    base = 1_700_000_000_000_000_000

    def record(path: Path, views: bool) -> None:
        rec = McapRecorder(path, MISSION, views=views, extra_metadata={"pid": "42"})
        for i, (k, d) in enumerate(frames):
            rec.handle(k, d, base + i * 1_000_000)
            if i == 7:  # a liveliness change, as LiveRecorder writes it in either mode
                rec._write(rec._view_channel(TOPIC_EVENTS, Log), TOPIC_EVENTS,
                           fv.log(base + i * 1_000_000, 6, "alive/x joined", "liveliness"), base + i * 1_000_000,
                           base + i * 1_000_000)
        rec.close()

    record(tmp_path / "live.mcap", views=True)
    record(tmp_path / "raw.mcap", views=False)
    stats = add_views(tmp_path / "raw.mcap", tmp_path / "after.mcap")
    live, live_meta = _messages(tmp_path / "live.mcap")
    raw, raw_meta = _messages(tmp_path / "raw.mcap")
    after, after_meta = _messages(tmp_path / "after.mcap")
    assert {"/drones", "/world/fire", "/metrics", "/events"} <= set(live) and "/drones" not in raw
    assert after == live
    assert stats["messages"] == sum(len(v) for v in live.values())
    assert after_meta["config"] == live_meta["config"] and "config" not in raw_meta
    assert after_meta["emberswarm"]["start_time_ns"] == raw_meta["emberswarm"]["start_time_ns"]
    assert after_meta["emberswarm"]["pid"] == "42"
    assert after_meta["emberswarm"]["views_added_from"] == "raw.mcap"
    with pytest.raises(ValueError, match="different output"):
        add_views(tmp_path / "raw.mcap", tmp_path / "raw.mcap")


def test_statustext_reaches_events_as_its_text(tmp_path):
    _record(tmp_path / "r.mcap", mission_frames(MISSION, drones=2, ticks=4, grid=16, snapshot_every=0))
    with open(tmp_path / "r.mcap", "rb") as f:
        texts = [Log.FromString(m.data).message for _s, ch, m in make_reader(f).iter_messages()
                 if ch.topic == TOPIC_EVENTS]
    assert "fire detected" in texts


def test_camera_frames_that_come_after_the_first_drone_cloud_are_stamped_no_later_than_it(tmp_path):
    """The config is asked for by a query, so it may arrive after the drones' first ticks: the camera's frames
    must still come first in log-time order, or a viewer cannot resolve the first clouds' frame."""
    frames = [f for f in mission_frames(MISSION, drones=3, ticks=6, grid=16, snapshot_every=0)]
    config = (keys.world_config(MISSION), json.dumps({"config": {"world": {"grid": 16}}}).encode())
    path = tmp_path / "late.mcap"
    rec = McapRecorder(path, MISSION)
    base = 1_700_000_000_000_000_000
    for i, (k, d) in enumerate([*frames[: len(frames) // 2], config, *frames[len(frames) // 2:]]):
        rec.handle(k, d, base + i * 1_000_000)
    rec.close()
    first: dict[str, tuple[int, int]] = {}
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            first.setdefault(channel.topic, (message.log_time, message.publish_time))
    assert rec.counts["/drones"] >= 2 and rec.counts["/tf"] == 1  # a cloud was written before the config came
    assert first["/tf"] <= first["/drones"] and first["/world/camera"] <= first["/drones"]
