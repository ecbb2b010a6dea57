"""One spec per message (protocol/specs.py): complete, the one source of the checks and the docs' tables, and a
field added to the XML and its spec is built, carried, checked, sized and documented with no other change."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from xml.etree import ElementTree

import pytest

from core.observation import OFF_THE_WIRE, Observations
from protocol import constants as C
from protocol import dialect, keys, messages, specs
from protocol.codec import Decoder, Encoder, mavlink
from protocol.errors import ProtocolError

ROOT = Path(__file__).resolve().parents[2]


def test_every_project_message_has_one_spec_naming_real_fields_keys_and_arrays():
    xml = ElementTree.parse(dialect.XML_PATH).getroot()
    names = [m.get("name") for m in xml.iter("message")]
    assert sorted(s.name for s in specs.SPECS) == sorted(names)
    kinds = {k.kind for k in keys.KEYS}
    for spec in specs.SPECS:
        fields = [f for f, _, _ in specs.xml_fields(spec)]
        assert spec.key in kinds, spec.name
        assert set(spec.checks) <= set(fields), spec.name
        for checks in spec.checks.values():
            for check in checks:
                for other in ("other", "radius"):
                    assert getattr(check, other, None) in (None, *fields), (spec.name, check)
        if spec.rows:
            assert set(spec.rows) == set(fields), spec.name
    obs_fields = {f.name for f in dataclasses.fields(Observations)} - set(OFF_THE_WIRE)
    obs_spec = specs.BY_NAME["EMBER_OBSERVATION"]
    assert {r.attr for r in obs_spec.rows.values()} | {obs_spec.source_row} == obs_fields
    assert [specs.by_link(d).name for d in ("up", "down", "peer")] == [
        "EMBER_FIRE_DETECTION", "EMBER_OBSERVATION", "EMBER_MAP_GOSSIP"]


def test_docs_tables_are_the_specs():
    doc = (ROOT / "docs" / "PROTOCOL.md").read_text()
    assert specs.markdown_tables() in doc, "docs/PROTOCOL.md's message tables are stale: print specs.markdown_tables()"


@pytest.mark.parametrize("spec", specs.SPECS, ids=lambda s: s.name)
def test_every_check_of_a_spec_refuses_on_decode(spec):
    """Each check (sender included) rejects a frame packed past it, with the field's name in the reason."""
    cls = getattr(mavlink, f"MAVLink_{spec.name.lower()}_message")
    good = {"grid": 64, "radius": 2, "role": 1, "origin": 3, "name": b"ok", "status": 0}
    values = {f: good.get(f, b"" if t == "char" else [0] * 25 if f.startswith("rho") else [0] * 8 if f == "n_new"
                   else 0) for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)}
    sysid = C.SYSID_WORLD if spec.source == specs.WORLD else 3
    Decoder().decode(bytes(cls(**values).pack(mavlink.MAVLink(None, sysid, 1))))  # the base is valid
    bad_of = {specs.Between: lambda c: c.hi + 1, specs.AtMost: lambda c: c.hi + 1, specs.Below: lambda c: 64,
              specs.Mask: lambda c: 1 << 49, specs.Finite: lambda c: float("nan"),
              specs.Printable: lambda c: b"\x01", specs.ZeroUnless: lambda c: 5}
    for name, checks in spec.checks.items():
        for check in checks:
            bad = dict(values, **{name: bad_of[type(check)](check)})
            if isinstance(check, specs.ZeroUnless):
                bad[check.other] = check.value + 1
            frame = bytes(cls(**bad).pack(mavlink.MAVLink(None, sysid, 1)))
            with pytest.raises(ProtocolError) as err:
                Decoder().decode(frame)
            assert err.value.reason == "out_of_range" and name in str(err.value), (name, check, err.value)
    if spec.source is not None:
        wrong = C.SYSID_WORLD if spec.source == specs.DRONE else 3
        with pytest.raises(ProtocolError, match="out_of_range"):
            Decoder().decode(bytes(cls(**values).pack(mavlink.MAVLink(None, wrong, 1))))
        with pytest.raises(ProtocolError, match="out_of_range"):
            messages.frame(Encoder(wrong), spec.name, **{k: v for k, v in values.items()})


def test_frame_names_unknown_messages_and_fields():
    with pytest.raises(ValueError, match="HEARTBEAT"):
        messages.frame(Encoder(3), "HEARTBEAT")
    with pytest.raises(TypeError, match="wind"):
        messages.frame(Encoder(C.SYSID_WORLD), "EMBER_TICK", wind=1)


# What a new field needs: its line in the XML and its check in the spec.  Nothing else of the copy changes.
_XML_FIELD = ('      <field type="uint8_t" name="radius">Detection radius in cells (1..3); bits outside the radius '
              'are 0.</field>\n')
_NEW_FIELD = '      <field type="uint8_t" name="wind_sector">Wind sector of the detection (0..7).</field>\n'
_SPEC_CHECKS = '"burning": (Mask(radius="radius"),), "radius": (Between(1, 3),)}'
_PROBE = r"""
import json
from comms.link import frame_bytes
from protocol import messages, specs
from protocol.codec import Decoder, Encoder, mavlink
from protocol.errors import ProtocolError

enc = Encoder(3)
got = Decoder().decode(messages.frame(enc, "EMBER_FIRE_DETECTION", tick=1, x=2, y=3, burning=1 << 24, radius=2,
                                      wind_sector=5))
old_builder = Decoder().decode(messages.fire_detection_frame(enc, 1, 2, 3, 1 << 24, 2))
try:
    messages.frame(enc, "EMBER_FIRE_DETECTION", tick=1, x=2, y=3, burning=0, radius=2, wind_sector=9)
    built_bad = "accepted"
except ProtocolError as err:
    built_bad = str(err)
raw = bytes(mavlink.MAVLink_ember_fire_detection_message(1, 2, 3, 0, 2, 9).pack(mavlink.MAVLink(None, 3, 1)))
try:
    Decoder().decode(raw)
    decoded_bad = "accepted"
except ProtocolError as err:
    decoded_bad = str(err)
print(json.dumps({"wind": got.wind_sector, "old_builder": [old_builder.radius, old_builder.wind_sector],
                  "built_bad": built_bad, "decoded_bad": decoded_bad, "up_bytes": frame_bytes("up"),
                  "documented": "| wind_sector | uint8 |" in specs.markdown_tables()}))
"""


def test_a_field_added_to_the_xml_and_its_spec_is_built_checked_sized_and_documented(tmp_path):
    tree = tmp_path / "tree"
    for pkg in ("core", "protocol", "comms"):
        shutil.copytree(ROOT / pkg, tree / pkg, ignore=shutil.ignore_patterns("_generated", "__pycache__"))
    xml = tree / "protocol" / "emberswarm.xml"
    text = xml.read_text()
    assert text.count(_XML_FIELD) == 1
    xml.write_text(text.replace(_XML_FIELD, _XML_FIELD + _NEW_FIELD))
    spec = tree / "protocol" / "specs.py"
    text = spec.read_text()
    assert text.count(_SPEC_CHECKS) == 1
    spec.write_text(text.replace(_SPEC_CHECKS, _SPEC_CHECKS[:-1] + ', "wind_sector": (AtMost(7),)}'))
    env = {**os.environ, "PYTHONPATH": str(tree)}
    r = subprocess.run([sys.executable, "-c", _PROBE], cwd=tree, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    from comms.link import frame_bytes

    assert out["wind"] == 5
    assert out["old_builder"] == [2, 0]  # a builder that does not know the field sends 0
    assert "out_of_range" in out["built_bad"] and "wind_sector" in out["built_bad"]
    assert "out_of_range" in out["decoded_bad"] and "wind_sector" in out["decoded_bad"]
    assert out["up_bytes"] == frame_bytes("up") + 1  # the modelled link's up frames grew by the field's byte
    assert out["documented"]
