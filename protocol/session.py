"""Zenoh session configuration in one place.

The embedded default (no arguments) is a peer that listens on an ephemeral TCP port on loopback only
(``tcp/127.0.0.1:0``) with multicast scouting off: a single machine, nothing exposed to the network.
Processes of a run on one host connect to each other by explicit endpoints; across hosts, give
``listen``/``connect`` endpoints (or ``mode="client"`` with a router's endpoint) and enable multicast
scouting only on a trusted LAN.  Endpoints are Zenoh locators ``<proto>/<host>:<port>`` (tcp, udp,
tls, quic), e.g. ``tcp/127.0.0.1:7447``.
"""

from __future__ import annotations

import json
import os
import re
import socket
from collections.abc import Sequence

import zenoh

from protocol.acl import ENV_CREDENTIALS, credentials_config
from protocol.errors import ProtocolError

MODES = ("peer", "client", "router")
LOOPBACK_LISTEN = "tcp/127.0.0.1:0"
# A client (a drone, the world or a tool reaching a mission through a router) waits this long for its router,
# retrying from every 0.1 s to every 1 s: processes of a mission start in any order, on any host.  Zenoh's own
# default for a client is to fail at once, so an agent started a moment before its router exited.
CLIENT_CONNECT_TIMEOUT_MS = 30_000
CLIENT_CONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
_ENDPOINT_RE = re.compile(r"(tcp|udp|tls|quic|ws|unixsock-stream)/[^\s#]+(#[^\s]*)?")


def _endpoints(name: str, values: Sequence[str] | str) -> list[str]:
    if isinstance(values, str):
        values = [values]
    out = []
    for v in values:
        if not isinstance(v, str) or not _ENDPOINT_RE.fullmatch(v):
            raise ProtocolError("bad_config", f"{name} endpoint {v!r} is not <proto>/<address>")
        out.append(v)
    return out


# A Zenoh json5 config file (TLS, authentication, ...) that every EmberSwarm session starts from.
ENV_ZENOH_CONFIG = "EMBERSWARM_ZENOH_CONFIG"


def make_config(mode: str = "peer", connect: Sequence[str] | str = (), listen: Sequence[str] | str = (),
                multicast: bool = False, *, lease_ms: int | None = None,
                shared_memory: bool | None = None, timestamping: bool | None = None,
                connect_timeout_ms: int = CLIENT_CONNECT_TIMEOUT_MS) -> zenoh.Config:
    """A ``zenoh.Config``; with no arguments: peer on loopback, ephemeral port, no multicast scouting.

    ``lease_ms`` shortens the transport lease (how fast a frozen peer is declared gone; Zenoh's default
    is 10 s); ``shared_memory`` switches Zenoh's shared-memory transport on/off (default: Zenoh's);
    ``timestamping`` on stamps every sample that enters the session without a timestamp with its arrival
    time (Zenoh's default: on for routers only).  ``connect_timeout_ms``: how long a client waits for its
    router before zenoh.open fails (peers and routers never wait: they retry in the background).
    """
    if mode not in MODES:
        raise ProtocolError("bad_config", f"zenoh mode {mode!r} must be one of {MODES}")
    connect_l = _endpoints("connect", connect)
    listen_l = _endpoints("listen", listen)
    if not listen_l and mode in ("peer", "router") and not multicast:
        listen_l = [LOOPBACK_LISTEN]
    cfg: dict = {
        "mode": mode,
        "scouting": {"multicast": {"enabled": bool(multicast)}},
        "connect": {"endpoints": connect_l},
    }
    if mode == "client":
        cfg["connect"].update(timeout_ms=int(connect_timeout_ms), retry=CLIENT_CONNECT_RETRY)
    if listen_l:
        cfg["listen"] = {"endpoints": listen_l}
    if lease_ms is not None:
        if not isinstance(lease_ms, int) or not 100 <= lease_ms <= 600_000:
            raise ProtocolError("bad_config", f"lease_ms {lease_ms!r} outside 100..600000")
        cfg["transport"] = {"link": {"tx": {"lease": lease_ms}}}
    if shared_memory is not None:
        cfg.setdefault("transport", {})["shared_memory"] = {"enabled": bool(shared_memory)}
    if timestamping is not None:
        cfg["timestamping"] = {"enabled": bool(timestamping)}
    creds = os.environ.get(ENV_CREDENTIALS)
    if creds:  # a router's access control and its users, or this session's login (protocol.acl)
        _merge(cfg, credentials_config(mode, creds))
    base = os.environ.get(ENV_ZENOH_CONFIG)
    try:
        if not base:
            return zenoh.Config.from_json5(json.dumps(cfg))
        # A site config (TLS, user/password auth, ...) with our settings laid over it leaf by leaf, so
        # that e.g. transport/auth from the file survives our transport/link/tx/lease.
        zcfg = zenoh.Config.from_file(base)
        for path, value in _leaves(cfg):
            if path in ("connect/endpoints", "listen/endpoints") and not value:
                continue
            zcfg.insert_json5(path, json.dumps(value))
        return zcfg
    except Exception as err:  # zenoh.ZError on values Zenoh rejects
        where = f" (with {base})" if base else ""
        raise ProtocolError("bad_config", f"zenoh rejected the config{where}: {err}") from None


def _merge(into: dict, other: dict) -> None:
    for key, value in other.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = value


# Set as one value over a site config: Zenoh has no default under it to set a leaf of
WHOLE_VALUES = {"connect/retry"}


def _leaves(tree: dict, prefix: str = ""):
    for key, value in tree.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict) and path not in WHOLE_VALUES:
            yield from _leaves(value, path + "/")
        else:
            yield path, value


def open_session(mode: str = "peer", connect: Sequence[str] | str = (), listen: Sequence[str] | str = (),
                 multicast: bool = False, *, config: zenoh.Config | None = None, **kwargs) -> zenoh.Session:
    """Open a Zenoh session (a context manager; close it).  ``config`` overrides the other arguments."""
    cfg = config if config is not None else make_config(mode, connect, listen, multicast, **kwargs)
    return zenoh.open(cfg)


def declare_keys(session: zenoh.Session, names: Sequence[str]) -> list[zenoh.KeyExpr]:
    """Declare the concrete keys a wildcard subscriber of ``session`` will receive samples on.  Hold the list
    for as long as the subscriber lives: a declared KeyExpr that Python collects is undeclared.

    Zenoh then routes a sample on such a key by its declared resource and the route cached there; on an
    undeclared key it matches the key against the subscriptions of every key beside it in the tree, for each
    sample.  docs/results/bench_distributed/declared_keys.json: a subscriber to drone/*/up, 250 drones in 5 peer
    processes that subscribe to their drone/<id>/down: 73 us of CPU a sample on undeclared keys, 8 us declared
    and held, 76 – 90 us declared and dropped."""
    return [session.declare_keyexpr(name) for name in names]


def free_port(host: str = "127.0.0.1") -> int:
    """An unused TCP port on ``host`` (for tests and single-host runs; racy by nature, retry on failure)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def loopback_endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"
