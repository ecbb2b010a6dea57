"""The generated pymavlink module of ``protocol/emberswarm.xml`` (MAVLink 2).

The XML is the only source.  On first import the module is generated with pymavlink's mavgen into
``protocol/_generated/emberswarm.py`` (git-ignored), whose first line records the SHA-256 of the XML
and the pymavlink version; when either changes the module is regenerated.  Generation is safe when
several processes import at once: each one generates into its own temporary directory and moves the
result into place with ``os.replace`` (atomic), so a reader never sees a half-written module.

Regenerate by hand (e.g. after editing the XML, or to inspect the code)::

    python -m protocol.dialect
"""

from __future__ import annotations

import binascii
import contextlib
import hashlib
import importlib
import importlib.util
import io
import os
import py_compile
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType

XML_PATH = Path(__file__).with_name("emberswarm.xml")
GENERATED_DIR = Path(__file__).with_name("_generated")
MODULE_NAME = "emberswarm"
MODULE_PATH = GENERATED_DIR / f"{MODULE_NAME}.py"
_INCLUDES = ("common.xml", "standard.xml", "minimal.xml")
_STAMP_PREFIX = "# emberswarm-dialect-stamp: "


def _pymavlink_dir() -> Path:
    import pymavlink

    return Path(pymavlink.__file__).parent


def _pymavlink_version() -> str:
    try:
        from importlib.metadata import version

        return version("pymavlink")
    except Exception:  # pragma: no cover - metadata missing in odd installs
        return "unknown"


def source_hash(xml_path: Path = XML_PATH) -> str:
    """SHA-256 over the XML bytes and the pymavlink version (the generator's output depends on both)."""
    h = hashlib.sha256()
    h.update(xml_path.read_bytes())
    h.update(b"\0pymavlink=" + _pymavlink_version().encode())
    h.update(b"\0wire=2.0")
    return h.hexdigest()


def generate(output: Path, xml_path: Path = XML_PATH) -> None:
    """Run mavgen (Python3, MAVLink 2) on ``xml_path`` and write a single module to ``output``.

    mavgen resolves ``<include>common.xml</include>`` next to the XML, so the XML is copied into a
    temporary directory together with pymavlink's shipped common.xml, standard.xml and minimal.xml.
    The result is moved into place with ``os.replace``.
    """
    from pymavlink.generator import mavgen

    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    v20 = _pymavlink_dir() / "dialects" / "v20"
    stamp = source_hash(xml_path)
    with tempfile.TemporaryDirectory(prefix="emberswarm-mavgen-") as tmp:
        tmpdir = Path(tmp)
        for name in _INCLUDES:
            shutil.copyfile(v20 / name, tmpdir / name)
        xml_copy = tmpdir / f"{MODULE_NAME}.xml"
        shutil.copyfile(xml_path, xml_copy)
        out_py = tmpdir / f"{MODULE_NAME}.py"
        opts = mavgen.Opts(str(out_py), wire_protocol="2.0", language="Python3", validate=True)
        chatter = io.StringIO()  # mavgen prints progress and upstream warnings; keep imports quiet
        with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            ok = mavgen.mavgen(opts, [str(xml_copy)])
        if ok is False or not out_py.is_file():
            raise RuntimeError(f"mavgen failed on {xml_path}:\n{chatter.getvalue()}")
        code = out_py.read_text()
        fd, staged = tempfile.mkstemp(prefix=f".{output.name}.", suffix=".tmp", dir=output.parent)
        try:
            with os.fdopen(fd, "w") as f:
                f.write(f"{_STAMP_PREFIX}{stamp}\n")
                f.write(code)
            os.chmod(staged, 0o644)  # mkstemp makes it 0600; other users of a shared install import it too
            os.replace(staged, output)
        except BaseException:
            if os.path.exists(staged):
                os.unlink(staged)
            raise


def _stamp_of(path: Path) -> str | None:
    try:
        with open(path) as f:
            first = f.readline()
    except OSError:
        return None
    return first[len(_STAMP_PREFIX):].strip() if first.startswith(_STAMP_PREFIX) else None


def _ensure_package_init() -> None:
    init = GENERATED_DIR / "__init__.py"
    if init.exists():
        return
    GENERATED_DIR.mkdir(parents=True, exist_ok=True)
    fd, staged = tempfile.mkstemp(prefix=".__init__.", suffix=".tmp", dir=GENERATED_DIR)
    with os.fdopen(fd, "w") as f:
        f.write('"""Generated from protocol/emberswarm.xml by protocol.dialect; do not edit."""\n')
    os.chmod(staged, 0o644)
    os.replace(staged, init)


def ensure_generated(force: bool = False) -> Path:
    """Generate the module if it is missing, stale (XML or pymavlink changed), or ``force``; and its bytecode."""
    if force or _stamp_of(MODULE_PATH) != source_hash():
        _ensure_package_init()
        generate(MODULE_PATH)
        importlib.invalidate_caches()
    _ensure_bytecode(MODULE_PATH)
    return MODULE_PATH


def _ensure_bytecode(source: Path) -> None:
    """Compile the module's .pyc even where Python writes none (PYTHONDONTWRITEBYTECODE, as on this project's
    machines): compiling its 1.8 MB of source took about 1 s in every process that imports the wire, and a
    mission starts dozens of them.  py_compile writes atomically, so processes starting together are safe; the
    import checks the .pyc against the source's mtime and size, as always."""
    cache = Path(importlib.util.cache_from_source(str(source)))
    try:
        if cache.stat().st_mtime >= source.stat().st_mtime:
            return
    except FileNotFoundError:
        pass
    try:
        py_compile.compile(str(source), cfile=str(cache), doraise=True)
    except (OSError, py_compile.PyCompileError):  # a read-only install: import compiles it, as before
        pass


def load() -> ModuleType:
    """The generated dialect module (``protocol._generated.emberswarm``), generating it if needed."""
    name = f"protocol._generated.{MODULE_NAME}"
    mod = sys.modules.get(name)
    if mod is not None:
        return mod
    ensure_generated()
    mod = importlib.import_module(name)
    install_fast_crc(mod)
    return mod


_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def _rev16(v: int) -> int:
    return (_REV8[v & 0xFF] << 8) | _REV8[v >> 8]


def crc_x25(buf: bytes | bytearray, crc: int = 0xFFFF) -> int:
    """MAVLink's CRC-16/MCRF4XX in C speed: the reflected CRC-CCITT equals ``binascii.crc_hqx`` on
    bit-reversed bytes with bit-reversed initial value and result (checked against pymavlink's own
    pure-Python ``x25crc_slow`` in the tests)."""
    return _rev16(binascii.crc_hqx(bytes(buf).translate(_REV8), _rev16(crc)))


class X25Crc:
    """Drop-in for pymavlink's ``x25crc`` class (same ``.crc`` / ``.accumulate`` interface)."""

    __slots__ = ("crc",)

    def __init__(self, buf: bytes | bytearray | None = None) -> None:
        self.crc = 0xFFFF
        if buf is not None:
            self.accumulate(buf)

    def accumulate(self, buf: bytes | bytearray | str | list) -> None:
        if isinstance(buf, str):
            buf = buf.encode()
        elif isinstance(buf, list):
            buf = bytes(buf)
        self.crc = crc_x25(buf, self.crc)

    accumulate_str = accumulate


def install_fast_crc(mod: ModuleType) -> None:
    """pymavlink computes its frame CRC in pure Python (~60 us per 150-byte frame) unless the optional
    ``fastcrc`` package is installed; give the generated module a C-speed equivalent instead."""
    if getattr(mod, "mcrf4xx", None) is None:
        mod.x25crc = X25Crc


def load_from(path: Path, name: str) -> ModuleType:
    """Import a generated module from an arbitrary file (used by the interop test)."""
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot import {path}")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main() -> None:
    path = ensure_generated(force=True)
    print(f"generated {path} from {XML_PATH} (sha256 {source_hash()[:16]}...)")


if __name__ == "__main__":
    main()
