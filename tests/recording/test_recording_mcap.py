"""MCAP recorder in-process: channels, schemas (MAVLink XML, protobuf), metadata, recover."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from emberswarm.recording.mcap_recorder import (
    ATTACHMENT_PREFIX,
    MAVLINK_ENCODING,
    MAVLINK_SCHEMA_ENCODING,
    McapRecorder,
    recover,
)
from emberswarm.recording.synthetic import mission_frames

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
    assert decoded["/drones"] == 8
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
