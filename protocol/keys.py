"""The Zenoh key space: every key expression of a mission is built (and parsed) here, nowhere else.

:data:`KEYS` is the one table of it: each kind of key, its path under ``ember/<mission>/`` (``{id}`` = a drone
or viewer id), what it carries, who may publish on it, what authenticates it when the mission signs and what
a forged sample gets (:func:`trust_table`).  The builders, :func:`parse` and docs/PROTOCOL.md's table
(:func:`markdown_table`, checked by tests/protocol/test_keys.py) all read it; ``ember/<mission>/**`` is
everything of one mission (recorders).

Mission names are ``[A-Za-z0-9_-]+`` (at most 64 characters); drone ids are 1..250.  Builders raise
``ProtocolError("bad_key")`` / ``ProtocolError("out_of_range")``; :func:`parse` turns a concrete key back
into ``KeyInfo(mission, kind, id)``.
"""

from __future__ import annotations

import functools
import re
from typing import NamedTuple

from protocol.constants import DRONE_ID_MAX, DRONE_ID_MIN
from protocol.errors import ProtocolError

ROOT = "ember"
MISSION_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
_ID_RE = re.compile(r"[1-9][0-9]{0,2}")

# kinds returned by parse()
DRONE_UP = "drone_up"
DRONE_DOWN = "drone_down"
DRONE_PEER = "drone_peer"
WORLD_TICK = "world_tick"
WORLD_SNAPSHOT = "world_snapshot"
WORLD_JOIN = "world_join"
WORLD_EVENTS = "world_events"
WORLD_STATUS = "world_status"
WORLD_CONFIG = "world_config"
WORLD_COMMAND = "world_command"
TRAINER_TRANSITIONS = "trainer_transitions"
TRAINER_POLICY = "trainer_policy"
ALIVE_DRONE = "alive_drone"
ALIVE_WORLD = "alive_world"
ALIVE_TRAINER = "alive_trainer"
ALIVE_VIEWER = "alive_viewer"


class Key(NamedTuple):
    kind: str
    path: str  # under ember/<mission>/; "{id}" is a drone (or viewer) id
    carries: str
    role: str  # the one role that may publish (answer, declare) on it: one of ROLES (deploy/'s access control)
    publisher: str  # that role's process, as the docs name it
    auth: str  # what authenticates a sample when the mission signs: one of AUTHENTICATIONS
    forged: str  # what a forged or replayed sample gets


# How a key's samples are authenticated when the mission signs (docs/PROTOCOL.md, "Trust").
MAVLINK_SIGNED = "MAVLink 2 signature"  # protocol.signing: every frame, per (system, component, link) timestamps
ENVELOPE = "envelope"  # protocol.envelope: HMAC over key, sender, counter, timestamp and payload
NONE_TOKEN = "none (a token carries no payload)"  # Zenoh liveliness; the router's access control in deploy/
AUTHENTICATIONS = (MAVLINK_SIGNED, ENVELOPE, NONE_TOKEN)
# The identities a router tells apart (protocol.acl): every agent process is a "drone" (the world hands ids out
# at join, so the id a drone may use is bound by its MAVLink system id and envelope sender, not by the router).
ROLES = ("drone", "world", "trainer", "gcs", "viewer")

_REFUSED = "refused by the decoder and counted by reason (`rejected_frames`)"
_SEALED = "refused and counted by reason (`rejected_payloads`)"
KEYS = (
    Key(DRONE_UP, "drone/{id}/up", "MAVLink frames drone -> world (EMBER_ACTION, HEARTBEAT, deposits, ...)",
        "drone", "the agent of drone `<id>` (system `<id>`, component 191)", MAVLINK_SIGNED, _REFUSED),
    Key(DRONE_DOWN, "drone/{id}/down", "MAVLink frames world -> drone (EMBER_OBSERVATION, vehicle heartbeat, ...)",
        "world", "the world, as drone `<id>`'s vehicle (system `<id>`, component 1)", MAVLINK_SIGNED, _REFUSED),
    Key(DRONE_PEER, "drone/{id}/peer", "gossip batch payload (payloads.encode_gossip_batch): the EMBER_MAP_GOSSIP "
        "frames drone `<id>` broadcasts to the other drones in one tick (link.mode = gossip)",
        "drone", "the agent of drone `<id>` (envelope sender `<id>`; its frames signed too)", ENVELOPE,
        _SEALED + "; the drones fly on the reports that came"),
    Key(WORLD_TICK, "world/tick", "EMBER_TICK frames (the lockstep clock)", "world", "the world (system 251)",
        MAVLINK_SIGNED, _REFUSED),
    Key(WORLD_SNAPSHOT, "world/snapshot", "snapshot payload (payloads.encode_snapshot)", "world",
        "the world (sender 251)", ENVELOPE,
        _SEALED + " by the MAVLink bridge; recorders store what came and show it unchecked"),
    Key(WORLD_JOIN, "world/join", "queryable: EMBER_JOIN_REQUEST in, EMBER_JOIN_REPLY out", "world",
        "answered by the world (system 251) only", MAVLINK_SIGNED,
        "refused (the reply must carry the request's nonce); every reply of a query is read, so a second "
        "replier cannot hide the world's"),
    Key(WORLD_EVENTS, "world/events", "STATUSTEXT, EMBER_PAYLOAD_DROP, EMBER_FIRE_DETECTION; COMMAND_ACK of "
        "ground-station commands (from the drone's system)", "world",
        "the world (system 251, or as drone `<id>`'s vehicle)", MAVLINK_SIGNED,
        "refused by the MAVLink bridge's decoder"),
    Key(WORLD_STATUS, "world/status", "JSON progress of the mission, one message per tick (tick, burning, burned, "
        "payload, seen, rates, rejected frames)", "world", "the world (sender 251)", ENVELOPE,
        _SEALED + " by `run`'s progress bar and the MAVLink bridge"),
    Key(WORLD_CONFIG, "world/config", "queryable: the world's resolved config, algorithm, episode seed, sync and "
        "deadline for actions, `deadline_ms` (JSON)", "world", "answered by the world (sender 251) only", ENVELOPE,
        _SEALED + "; the reply is bound to the query's nonce and every reply is read, so drones fly the "
        "world's config; a drone whose key is not the world's stops, naming both keys' fingerprints"),
    Key(WORLD_COMMAND, "world/command", "COMMAND_LONG frames of ground stations, as `emberswarm mavlink` received "
        "them (signed with the mission key when the mission is signed); docs/MAVLINK.md", "gcs",
        "`emberswarm mavlink` (the ground station's system)", MAVLINK_SIGNED, _REFUSED),
    Key(TRAINER_TRANSITIONS, "trainer/transitions", "transitions payload (payloads.encode_transitions)", "drone",
        "the agent of the drone the batch is of (sender = its drone id)", ENVELOPE,
        _SEALED + " by the trainer: the replay buffer does not grow"),
    Key(TRAINER_POLICY, "trainer/policy", "policy payload (payloads.encode_policy)", "trainer",
        "the trainer (sender 252)", ENVELOPE,
        _SEALED + " by every drone: no swap; a version more than `POLICY_VERSION_STEP_MAX` above the one flown "
        "is refused too, so the trainer's next update is still taken"),
    Key(ALIVE_DRONE, "alive/drone/{id}", "liveliness token of a drone", "drone", "the agent of drone `<id>`",
        NONE_TOKEN, "the world ignores a token's arrival (a drone joins through world/join); only the real "
        "agent's token leaving frees its drone"),
    Key(ALIVE_WORLD, "alive/world", "liveliness token of the world", "world", "the world", NONE_TOKEN,
        "a forged token that leaves makes the drones join again (same ids): a router's access control "
        "(deploy/) keeps it out"),
    Key(ALIVE_TRAINER, "alive/trainer", "liveliness token of the trainer", "trainer", "the trainer", NONE_TOKEN,
        "drones stream their transitions (sealed) to a trainer that is not there: traffic, no effect on flight"),
    Key(ALIVE_VIEWER, "alive/viewer/{id}", "liveliness token of a recorder or viewer (id = any 1..250, its choice)",
        "viewer", "a recorder or viewer", NONE_TOKEN, "`run` waits for it at start only"),
)
_PATH = {k.kind: k.path for k in KEYS}
_ID = "{id}"
# parse(): a key's segments after the mission, any id replaced by "{id}" -> its kind
_KIND_OF_SHAPE = {tuple(k.path.split("/")): k.kind for k in KEYS}


def template(kind: str) -> str:
    """The key of ``kind`` as the docs write it: ``ember/<mission>/drone/<id>/up``."""
    return f"{ROOT}/<mission>/{_PATH[kind].replace(_ID, '<id>')}"


def markdown_table() -> str:
    """docs/PROTOCOL.md's table of the key space."""
    rows = [f"| `{template(k.kind)}` | {k.carries} |" for k in KEYS]
    return "\n".join(["| key | content |", "|---|---|", *rows,
                      f"| `{ROOT}/<mission>/**` | everything of one mission (recorders) |"])


def trust_table() -> str:
    """docs/PROTOCOL.md's table of who may publish on each key, what authenticates it, what a forgery gets."""
    rows = [f"| `{template(k.kind)}` | {k.role}: {k.publisher} | {k.auth} | {k.forged} |" for k in KEYS]
    return "\n".join(["| key | may publish (role: process) | authenticated by (signed mission) | a forged or "
                      "replayed sample |", "|---|---|---|---|", *rows])


class KeyInfo(NamedTuple):
    mission: str
    kind: str
    id: int | None  # drone (or viewer) id for per-drone keys, else None


def check_mission(mission: str) -> str:
    if not isinstance(mission, str) or not MISSION_RE.fullmatch(mission):
        raise ProtocolError("bad_key", f"mission name {mission!r} must match [A-Za-z0-9_-]{{1,64}}")
    return mission


def check_id(drone_id: int) -> int:
    if isinstance(drone_id, bool) or not isinstance(drone_id, int) or not DRONE_ID_MIN <= drone_id <= DRONE_ID_MAX:
        raise ProtocolError("out_of_range", f"drone id {drone_id!r} outside {DRONE_ID_MIN}..{DRONE_ID_MAX}")
    return drone_id


def mission_prefix(mission: str) -> str:
    return f"{ROOT}/{check_mission(mission)}"


def mission_all(mission: str) -> str:
    """Wildcard of every key of the mission (recorders, viewers)."""
    return f"{mission_prefix(mission)}/**"


def build(mission: str, kind: str, id: int | None = None) -> str:
    """The key of ``kind`` (one of the kind constants), the inverse of :func:`parse`."""
    if kind not in _PATH:
        raise ProtocolError("bad_key", f"unknown key kind {kind!r}")
    path = _PATH[kind]
    if _ID in path:
        if id is None:
            raise ProtocolError("bad_key", f"{kind} needs an id")
        path = path.replace(_ID, str(check_id(id)))
    elif id is not None:
        raise ProtocolError("bad_key", f"{kind} takes no id")
    return f"{mission_prefix(mission)}/{path}"


def every(mission: str, kind: str) -> str:
    """Wildcard of the keys of a per-id ``kind``, every id (e.g. the world subscribes to every drone's up)."""
    if _ID not in _PATH.get(kind, ""):
        raise ProtocolError("bad_key", f"{kind!r} is not a per-id kind")
    return f"{mission_prefix(mission)}/{_PATH[kind].replace(_ID, '*')}"


def each(mission: str, kind: str, drones: int = DRONE_ID_MAX) -> list[str]:
    """The concrete keys under :func:`every` of ``kind`` for drone ids 1..``drones`` (what a wildcard subscriber
    declares, protocol.session.declare_keys)."""
    if _ID not in _PATH.get(kind, ""):
        raise ProtocolError("bad_key", f"{kind!r} is not a per-id kind")
    return [build(mission, kind, i) for i in range(1, drones + 1)]


def mission_concrete(mission: str) -> list[str]:
    """Every concrete key one mission's samples can come on (liveliness tokens are not samples): each drone kind
    for ids 1..DRONE_ID_MAX and the world's and trainer's keys (a recorder of ``mission_all`` declares them)."""
    out = []
    for k in KEYS:
        if k.kind.startswith("alive_"):
            continue
        out.extend(each(mission, k.kind) if _ID in k.path else [build(mission, k.kind)])
    return out


def drone_up(mission: str, drone_id: int) -> str:
    return build(mission, DRONE_UP, drone_id)


def drone_down(mission: str, drone_id: int) -> str:
    return build(mission, DRONE_DOWN, drone_id)


def drone_peer(mission: str, drone_id: int) -> str:
    return build(mission, DRONE_PEER, drone_id)


def drones_peer(mission: str) -> str:
    """Wildcard of every drone's gossip broadcasts (every drone process subscribes to this)."""
    return every(mission, DRONE_PEER)


def drones_up(mission: str) -> str:
    """Wildcard of every drone's up channel (the world subscribes to this)."""
    return every(mission, DRONE_UP)


def drones_down(mission: str) -> str:
    return every(mission, DRONE_DOWN)


def world_tick(mission: str) -> str:
    return build(mission, WORLD_TICK)


def world_snapshot(mission: str) -> str:
    return build(mission, WORLD_SNAPSHOT)


def world_join(mission: str) -> str:
    return build(mission, WORLD_JOIN)


def world_events(mission: str) -> str:
    return build(mission, WORLD_EVENTS)


def world_status(mission: str) -> str:
    return build(mission, WORLD_STATUS)


def world_command(mission: str) -> str:
    return build(mission, WORLD_COMMAND)


def world_config(mission: str) -> str:
    return build(mission, WORLD_CONFIG)


def trainer_transitions(mission: str) -> str:
    return build(mission, TRAINER_TRANSITIONS)


def trainer_policy(mission: str) -> str:
    return build(mission, TRAINER_POLICY)


def alive_drone(mission: str, drone_id: int) -> str:
    return build(mission, ALIVE_DRONE, drone_id)


def alive_drones(mission: str) -> str:
    """Wildcard of all drone liveliness tokens."""
    return every(mission, ALIVE_DRONE)


def alive_world(mission: str) -> str:
    return build(mission, ALIVE_WORLD)


def alive_trainer(mission: str) -> str:
    return build(mission, ALIVE_TRAINER)


def alive_viewer(mission: str, viewer_id: int) -> str:
    return build(mission, ALIVE_VIEWER, viewer_id)


def alive_viewers(mission: str) -> str:
    """Wildcard of the liveliness tokens of recorders and viewers."""
    return every(mission, ALIVE_VIEWER)


def alive_all(mission: str) -> str:
    return f"{mission_prefix(mission)}/alive/**"


def _parse_id(text: str) -> int:
    if not _ID_RE.fullmatch(text):
        raise ProtocolError("bad_key", f"drone id {text!r} is not a canonical decimal")
    return check_id(int(text))


def parse(key: str) -> KeyInfo:
    """``KeyInfo(mission, kind, id)`` of a concrete key (no wildcards); ProtocolError otherwise."""
    if not isinstance(key, str):
        raise ProtocolError("bad_key", f"key must be str, got {type(key).__name__}")
    return _parse(key)


# Every sample a node receives is parsed (the world: a drone's action each tick), mostly the same few hundred
# keys: cached (~6 us -> well under 1 us).  A key that does not parse raises and is never cached.
@functools.lru_cache(maxsize=4096)
def _parse(key: str) -> KeyInfo:
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != ROOT:
        raise ProtocolError("bad_key", f"{key[:80]!r} is not under {ROOT}/<mission>/")
    mission = check_mission(parts[1])
    rest = parts[2:]
    ids = [i for i, seg in enumerate(rest) if seg[:1].isdigit() or seg[:1] in ("+", "-")]  # where an id can stand
    shape = tuple(_ID if i in ids else seg for i, seg in enumerate(rest))
    kind = _KIND_OF_SHAPE.get(shape)
    if kind is None or len(ids) > 1:
        raise ProtocolError("bad_key", f"{key[:80]!r} is not an EmberSwarm key")
    return KeyInfo(mission, kind, _parse_id(rest[ids[0]]) if ids else None)
