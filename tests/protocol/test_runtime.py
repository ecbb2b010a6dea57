"""protocol.runtime: one way to be on Zenoh; leaving the block (also by an exception) releases everything."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from protocol import keys
from protocol.runtime import Runtime
from protocol.session import free_port, loopback_endpoint


def _wait(cond, seconds: float = 10.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return False


def test_a_process_leaving_its_runtime_takes_its_tokens_and_queryables_with_it():
    port, m = free_port(), "rt1"
    alive: set[str] = set()

    def on_alive(sample):
        key = str(sample.key_expr)
        (alive.add if sample.kind == zenoh.SampleKind.PUT else alive.discard)(key)

    with Runtime(listen=[loopback_endpoint(port)], lease_ms=2000) as watcher:
        watcher.alive_subscriber(keys.alive_drones(m), on_alive)
        with pytest.raises(RuntimeError, match="boom"), Runtime(connect=[loopback_endpoint(port)]) as drone:
            drone.token(keys.alive_drone(m, 7))
            drone.queryable(keys.world_config(m), lambda q: q.reply(q.key_expr, b'{"ok": 1}'))
            assert _wait(lambda: keys.alive_drone(m, 7) in alive)
            assert watcher.ask(keys.world_config(m), wait_s=10, accept=lambda raw: raw) == b'{"ok": 1}'
            raise RuntimeError("boom")
        assert drone.session is None and drone.handles == []
        assert _wait(lambda: keys.alive_drone(m, 7) not in alive)  # the token went with the process
        assert watcher.query(keys.world_config(m), timeout=0.5) is None  # and so did its queryable


def test_ask_retries_until_a_reply_is_accepted_and_gives_up_at_its_deadline():
    port, m = free_port(), "rt2"
    tries = []

    def answer(q):
        tries.append(1)
        q.reply(q.key_expr, b"late" if len(tries) < 3 else b"good")

    with Runtime(listen=[loopback_endpoint(port)]) as world, Runtime(connect=[loopback_endpoint(port)]) as agent:
        world.queryable(keys.world_join(m), answer)
        got = agent.ask(keys.world_join(m), wait_s=20, retry_s=0.05, accept=lambda raw: raw if raw == b"good" else None)
        assert got == b"good" and len(tries) >= 3
        t0 = time.monotonic()
        assert agent.ask(keys.world_config(m), wait_s=0.5, retry_s=0.05, timeout=0.2) is None  # nobody answers
        assert time.monotonic() - t0 < 5
        stop = threading.Event()
        stop.set()
        assert agent.ask(keys.world_join(m), wait_s=20, stop=stop) is None  # a stopped process asks no more
