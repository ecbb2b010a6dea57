from __future__ import annotations

import importlib.util
import multiprocessing as mp
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pymavlink

from protocol import constants as C
from protocol import dialect
from protocol.codec import Decoder, mavlink
from protocol.dialect import X25Crc, crc_x25

V20 = Path(pymavlink.__file__).parent / "dialects" / "v20"


def _custom_ids() -> list[int]:
    return [int(i) for i in re.findall(r'<message id="(\d+)"', dialect.XML_PATH.read_text())]


def test_ids_in_private_range_and_free():
    ids = _custom_ids()
    assert ids and all(C.MSG_ID_FIRST <= i <= C.MSG_ID_LAST for i in ids)
    taken = set()
    for xml in V20.glob("*.xml"):
        if xml.name != "emberswarm.xml":
            taken |= {int(i) for i in re.findall(r'<message id="(\d+)"', xml.read_text())}
    assert not taken & set(ids)
    for i in ids:
        assert i in mavlink.mavlink_map


def test_every_message_fits_one_frame():
    for i in _custom_ids():
        assert mavlink.mavlink_map[i].unpacker.size <= C.MAX_MAVLINK_PAYLOAD


def test_generated_module_is_stamped_with_the_xml_hash():
    first = dialect.MODULE_PATH.read_text().splitlines()[0]
    assert first.endswith(dialect.source_hash())
    assert dialect.load() is mavlink


def test_the_generated_module_gets_its_bytecode_even_where_python_writes_none(tmp_path):
    """PYTHONDONTWRITEBYTECODE (set on this project's machines) would make every process compile 1.8 MB."""
    out = tmp_path / "gen" / "mod.py"
    dialect.generate(out)
    script = (f"import sys; sys.path.insert(0, {str(dialect.XML_PATH.parents[1])!r}); from pathlib import Path; "
              f"from protocol import dialect; dialect._ensure_bytecode(Path({str(out)!r}))")
    subprocess.run([sys.executable, "-c", script], check=True, timeout=120,
                   env={"PYTHONDONTWRITEBYTECODE": "1", "PATH": "/usr/bin:/bin"})
    header = Path(importlib.util.cache_from_source(str(out))).read_bytes()[:16]
    st = out.stat()
    # what the import checks before it takes a .pyc: this Python's magic, and the source's mtime and size
    assert header[:4] == importlib.util.MAGIC_NUMBER and int.from_bytes(header[4:8], "little") == 0
    assert int.from_bytes(header[8:12], "little") == int(st.st_mtime) & 0xFFFFFFFF
    assert int.from_bytes(header[12:16], "little") == st.st_size & 0xFFFFFFFF


def test_regenerates_when_the_xml_changes(tmp_path):
    xml = tmp_path / "emberswarm.xml"
    shutil.copyfile(dialect.XML_PATH, xml)
    out = tmp_path / "gen" / "mod.py"
    dialect.generate(out, xml)
    h1 = dialect._stamp_of(out)
    xml.write_text(xml.read_text().replace("Simulation tick", "Simulation tick (edited)"))
    assert dialect.source_hash(xml) != h1
    dialect.generate(out, xml)
    assert dialect._stamp_of(out) == dialect.source_hash(xml)
    assert not list(out.parent.glob("*.tmp"))


def _gen_worker(out: str) -> None:
    dialect.generate(Path(out))


def test_concurrent_generation_is_atomic(tmp_path):
    out = tmp_path / "gen.py"
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_gen_worker, args=(str(out),)) for _ in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    mod = dialect.load_from(out, "emberswarm_concurrent")
    assert 43000 in mod.mavlink_map
    assert not list(tmp_path.glob("*.tmp"))


def test_fast_crc_matches_pymavlink_slow_crc():
    import random

    from pymavlink.generator.mavcrc import x25crc_slow

    rng = random.Random(1)
    for n in range(0, 300, 3):
        b = bytes(rng.randrange(256) for _ in range(n))
        assert crc_x25(b) == x25crc_slow(b).crc
        c = X25Crc(b[: n // 2])
        c.accumulate(b[n // 2:])
        assert c.crc == x25crc_slow(b).crc


def test_interop_with_an_independently_generated_module(tmp_path, pool):
    """mavgen's command line on the same XML, in tmp_path: frames decode identically both ways."""
    for name in ("common.xml", "standard.xml", "minimal.xml"):
        shutil.copyfile(V20 / name, tmp_path / name)
    shutil.copyfile(dialect.XML_PATH, tmp_path / "emberswarm.xml")
    out = tmp_path / "indep.py"
    subprocess.run([sys.executable, "-m", "pymavlink.tools.mavgen", "--lang=Python3", "--wire-protocol=2.0",
                    f"--output={out}", str(tmp_path / "emberswarm.xml")], check=True, capture_output=True)
    other = dialect.load_from(out, "emberswarm_independent")
    theirs = other.MAVLink(None, srcSystem=5, srcComponent=C.COMP_AGENT)
    ours = Decoder()
    # theirs -> ours
    for msg in (other.MAVLink_ember_action_message(7, 8, 1, 2**32 - 1),
                other.MAVLink_ember_observation_message(3, 1, 2, 300, list(range(25)), [65535] * 25, 1, 2**48, 0,
                                                        255, 10000, 255, 3, -1.5, list(range(8))),
                other.MAVLink_ember_fire_detection_message(1, 5, 6, 1 << 24, 1),
                other.MAVLink_heartbeat_message(2, 0, 1, 0, 4, 3)):
        frame = bytes(msg.pack(theirs))
        got = ours.decode(frame)
        assert got.to_dict() == theirs.decode(bytearray(frame)).to_dict()
        assert got.get_srcSystem() == 5
    # ours -> theirs (every kind of frame we produce)
    for frame in pool:
        a = ours.decode(frame)
        b = other.MAVLink(None).decode(bytearray(frame))
        assert a.to_dict() == b.to_dict()
        assert (a.get_srcSystem(), a.get_srcComponent(), a.get_seq()) == (b.get_srcSystem(), b.get_srcComponent(),
                                                                            b.get_seq())
