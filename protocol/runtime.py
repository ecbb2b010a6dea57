"""One way for every process of a mission (world, agent, trainer, recorder, viewer, bridge) to be on Zenoh.

A :class:`Runtime` opens the session (protocol.session), declares what the process publishes, subscribes
to, answers and its liveliness tokens, asks with retries, and shuts down: on any exit of its ``with``
block every handle is undeclared (newest first) and then the session is closed, so no process leaves a
token or a queryable behind::

    with Runtime(mode="peer", connect=["tcp/127.0.0.1:7447"]) as rt:
        rt.token(keys.alive_trainer(mission))
        rt.subscriber(keys.trainer_transitions(mission), on_transitions)
        pub = rt.publisher(keys.trainer_policy(mission))
        config = rt.ask(keys.world_config(mission), wait_s=10, accept=json.loads)
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import zenoh

from protocol.session import declare_keys, open_session

T = TypeVar("T")


class Runtime:
    """A Zenoh session and the handles declared on it, released together (a context manager)."""

    def __init__(self, mode: str = "peer", connect: Sequence[str] = (), listen: Sequence[str] = (),
                 lease_ms: int | None = None, **session_options: Any) -> None:
        """``session_options``: the other settings of protocol.session.make_config, e.g. ``timestamping=True``
        (the recorder's: each sample stamped as it arrives)."""
        self.mode, self.connect, self.listen, self.lease_ms = mode, list(connect), list(listen), lease_ms
        self.session_options = session_options
        self.session: zenoh.Session | None = None
        self.handles: list[Any] = []
        self.key_exprs: dict[str, zenoh.KeyExpr] = {}  # declared keys, held until the session closes

    def __enter__(self) -> Runtime:
        kwargs = {} if self.lease_ms is None else {"lease_ms": self.lease_ms}
        self.session = open_session(self.mode, self.connect, self.listen, **kwargs, **self.session_options)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        while self.handles:
            self.release(self.handles[-1])
        if self.session is not None:
            self.session.close()
            self.session = None

    # ------------------------------------------------------------------ declarations
    def _keep(self, handle: T) -> T:
        self.handles.append(handle)
        return handle

    def subscriber(self, key: str, callback: Callable | Any, *, direct: bool = False, **kwargs: Any):
        """A subscriber whose ``callback`` runs for each sample.  By default zenoh-python runs it on a Python
        thread of this subscriber's own; ``direct`` runs it on Zenoh's network thread instead, for a quick
        callback that only hands the sample on (it must never block or call Zenoh).  Measured with 50
        subscribers in one process, one sample each in turn: a thread of its own per subscriber costs ~10 us
        more CPU per sample than ``direct`` with a SimpleQueue.  ``callback`` may also be a Zenoh channel
        (``zenoh.handlers.FifoChannel(n)``, ``RingChannel(n)``): the samples wait there, with no Python call
        per sample, until the subscriber's ``try_recv`` takes them."""
        if direct:
            callback = zenoh.handlers.Callback(callback, indirect=False)
        return self._keep(self.session.declare_subscriber(key, callback, **kwargs))

    def publisher(self, key: str, **kwargs: Any):
        return self._keep(self.session.declare_publisher(key, **kwargs))

    def queryable(self, key: str, callback: Callable):
        return self._keep(self.session.declare_queryable(key, callback))

    def declare_keys(self, names: Sequence[str]) -> None:
        """protocol.session.declare_keys: the concrete keys a wildcard subscriber here will receive on, each
        declared once however many missions ask for it (an agent that stays flies one after another)."""
        new = [name for name in dict.fromkeys(names) if name not in self.key_exprs]
        self.key_exprs.update(zip(new, declare_keys(self.session, new), strict=True))

    def token(self, key: str):
        """A liveliness token: the others see this process (or drone) at ``key`` while it is declared."""
        return self._keep(self.session.liveliness().declare_token(key))

    def alive_subscriber(self, key: str, callback: Callable, history: bool = True):
        """Liveliness changes under ``key`` (with ``history``: the tokens already declared, too)."""
        return self._keep(self.session.liveliness().declare_subscriber(key, callback, history=history))

    def release(self, handle: Any) -> None:
        """Undeclare one handle now (best effort: a closed session has dropped it already)."""
        if handle in self.handles:
            self.handles.remove(handle)
        try:
            handle.undeclare()
        except Exception:
            pass

    # ------------------------------------------------------------------ asking
    def replies(self, key: str, payload: bytes | None = None, timeout: float = 2.0) -> list[bytes]:
        """Every good reply to one query, in arrival order.  No consolidation: Zenoh's default keeps one reply
        per key expression, so a second replier on the key could hide the real one."""
        kwargs: dict[str, Any] = {"timeout": timeout, "consolidation": zenoh.ConsolidationMode.NONE}
        if payload is not None:
            kwargs["payload"] = payload
        return [reply.ok.payload.to_bytes() for reply in self.session.get(key, **kwargs) if reply.ok is not None]

    def query(self, key: str, payload: bytes | None = None, timeout: float = 2.0) -> bytes | None:
        """The first good reply to one query, or None (no answer within ``timeout`` seconds)."""
        got = self.replies(key, payload, timeout)
        return got[0] if got else None

    def ask(self, key: str, *, wait_s: float, accept: Callable[[bytes], T | None] = lambda raw: raw,
            payload: Callable[[], bytes] | None = None, retry_s: float = 0.2, timeout: float = 2.0,
            stop: threading.Event | None = None, accept_with: Callable[[bytes, bytes], T | None] | None = None,
            ) -> T | None:
        """Query ``key`` until a reply is accepted (``accept`` returns it, not None) or ``wait_s`` seconds
        pass or ``stop`` is set; None then.  ``payload`` makes each try's request (e.g. a fresh nonce);
        ``accept_with(request, reply)`` replaces ``accept`` where the reply must answer that request.  Every
        reply of a try is offered, so a replier that answers first with junk cannot starve the real one."""
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and not (stop is not None and stop.is_set()):
            request = None if payload is None else payload()
            for raw in self.replies(key, request, min(timeout, max(wait_s, 0.1))):
                got = accept(raw) if accept_with is None else accept_with(request or b"", raw)
                if got is not None:
                    return got
            time.sleep(retry_s)
        return None
