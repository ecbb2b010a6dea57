"""Every process is a node (issue 46): each opens its Zenoh session through protocol.runtime.Runtime and stops
on signals through nodes.signals, never by hand.

Statically, over every module of nodes/ (found with pkgutil, so a new node file is checked without being
named here); behaviourally, for the recorder, the viewer and the bridge (the three that were not nodes):
with protocol.runtime's open_session counted and zenoh.open counted, each opens exactly the sessions its
runtime opens, closes them, and leaves the signal handlers as it found them."""

from __future__ import annotations

import ast
import importlib.util
import pkgutil
import signal
import threading
from pathlib import Path

import pytest
import zenoh

import nodes
import protocol.runtime
from nodes.signals import stop_on_signals
from protocol.session import free_port

MISSION = "runtime-test"


# ---------------------------------------------------------------------------------------------- static
def node_modules() -> dict[str, Path]:
    """Every module of the nodes package, by name, with its file."""
    found = {}
    for info in pkgutil.iter_modules(nodes.__path__):
        spec = importlib.util.find_spec(f"nodes.{info.name}")
        found[info.name] = Path(spec.origin)
    return found


def _called(func: ast.expr) -> str:
    return ast.unparse(func)


def by_hand(source: str) -> list[str]:
    """What ``source`` does by hand that a node leaves to its runtime or to nodes.signals: open a Zenoh session
    (open_session, zenoh.open) or set a signal handler (signal.signal); one line each."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and any(a.name == "open_session" for a in node.names):
            found.append(f"line {node.lineno}: imports open_session")
        elif isinstance(node, ast.Call) and _called(node.func) in ("open_session", "session.open_session",
                                                                  "zenoh.open", "signal.signal"):
            found.append(f"line {node.lineno}: calls {_called(node.func)}")
    return found


def nodes_without_runtime(source: str) -> list[str]:
    """The node classes (``class ...Node``) of a module that never makes a ``Runtime``."""
    tree = ast.parse(source)
    classes = [c.name for c in tree.body if isinstance(c, ast.ClassDef) and c.name.endswith("Node")]
    makes = any(isinstance(n, ast.Call) and _called(n.func).split(".")[-1] == "Runtime" for n in ast.walk(tree))
    return [] if makes else classes


def test_the_scan_finds_every_process():
    assert {"world", "agent", "trainer", "recorder", "viewer", "bridge", "signals"} <= set(node_modules())


def test_no_node_opens_a_session_or_sets_a_signal_handler_by_hand():
    bad = {}
    for name, path in node_modules().items():
        if name == "signals":  # the one signal path itself
            continue
        found = by_hand(path.read_text())
        if found:
            bad[name] = found
    assert not bad, bad


def test_every_node_class_is_on_a_runtime():
    classes, bad = 0, {}
    for name, path in node_modules().items():
        source = path.read_text()
        classes += sum(1 for c in ast.parse(source).body if isinstance(c, ast.ClassDef) and c.name.endswith("Node"))
        if missing := nodes_without_runtime(source):
            bad[name] = missing
    assert classes >= 6  # world, agent, trainer, recorder, viewer, bridge
    assert not bad, bad


def test_the_scan_fails_a_node_that_opens_its_own_session():
    own = ("from protocol.session import open_session\nimport signal\n\nclass TickNode:\n    def run(self):\n"
           "        signal.signal(signal.SIGINT, lambda *_: None)\n        with open_session('peer') as s:\n"
           "            pass\n")
    assert by_hand(own) == ["line 1: imports open_session", "line 6: calls signal.signal",
                            "line 7: calls open_session"]
    assert nodes_without_runtime(own) == ["TickNode"]
    assert by_hand("import zenoh\nzenoh.open(zenoh.Config())\n") == ["line 2: calls zenoh.open"]
    on_runtime = "from protocol.runtime import Runtime\n\nclass TickNode:\n    def run(self):\n        Runtime()\n"
    assert by_hand(on_runtime) == [] and nodes_without_runtime(on_runtime) == []


# ---------------------------------------------------------------------------------------------- behaviour
@pytest.fixture
def opened(monkeypatch):
    """The sessions opened through protocol.runtime, and how many zenoh.open calls there were in all."""
    through_runtime: list[zenoh.Session] = []
    zenoh_opens: list[int] = []
    real_open_session, real_zenoh_open = protocol.runtime.open_session, zenoh.open

    def runtime_open(*args, **kwargs):
        session = real_open_session(*args, **kwargs)
        through_runtime.append(session)
        return session

    def counted_zenoh_open(*args, **kwargs):
        zenoh_opens.append(1)
        return real_zenoh_open(*args, **kwargs)

    monkeypatch.setattr(protocol.runtime, "open_session", runtime_open)
    monkeypatch.setattr(zenoh, "open", counted_zenoh_open)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield through_runtime, zenoh_opens
    assert {s: signal.getsignal(s) for s in handlers} == handlers  # restored by nodes.signals


def _opens_through_runtime(opened, run) -> dict:
    through_runtime, zenoh_opens = opened
    stats = run()
    assert len(through_runtime) == 1 and len(zenoh_opens) == 1  # its one session, opened by its runtime
    assert through_runtime[0].is_closed()
    return stats


def test_the_recorder_opens_its_session_through_the_runtime(opened, tmp_path):
    from nodes.recorder import record

    stats = _opens_through_runtime(opened, lambda: record(MISSION, tmp_path / "r.mcap", duration=0.3))
    assert stats["out"] == str(tmp_path / "r.mcap") and (tmp_path / "r.mcap").stat().st_size > 0


def test_the_viewer_opens_its_session_through_the_runtime(opened, tmp_path):
    from nodes.viewer import view

    _opens_through_runtime(opened, lambda: view(MISSION, save=str(tmp_path / "v.rrd"), duration=0.3))
    assert (tmp_path / "v.rrd").stat().st_size > 0


def test_the_bridge_opens_its_session_through_the_runtime(opened):
    from nodes.bridge import bridge

    out = f"udpout:127.0.0.1:{free_port()}"
    stats = _opens_through_runtime(opened, lambda: bridge(MISSION, out, duration=0.3))
    assert stats["out"] == out and stats["vehicles"] == 0  # no world: nothing to show


# ---------------------------------------------------------------------------------------------- signals
def test_a_first_signal_sets_the_stop_and_a_second_interrupts():
    before = signal.getsignal(signal.SIGTERM)
    stop = threading.Event()
    with stop_on_signals(stop) as got:
        assert got is stop and signal.getsignal(signal.SIGTERM) is not before
        signal.raise_signal(signal.SIGTERM)
        assert stop.is_set()
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGTERM) is before


def test_without_second_interrupts_every_signal_only_sets_the_stop():
    stop = threading.Event()
    with stop_on_signals(stop, second_interrupts=False):
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGINT):
            signal.raise_signal(s)
        assert stop.is_set()


def test_outside_the_main_thread_no_handler_is_installed():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    inside: list[dict] = []
    stop = threading.Event()

    def in_a_thread() -> None:
        with stop_on_signals(stop):
            inside.append({s: signal.getsignal(s) for s in before})

    t = threading.Thread(target=in_a_thread)
    t.start()
    t.join(10)
    assert inside == [before] and not stop.is_set()
