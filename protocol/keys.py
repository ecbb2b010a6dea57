"""The Zenoh key space: every key expression of a mission is built (and parsed) here, nowhere else.

::

    ember/<mission>/drone/<id>/up          MAVLink frames drone -> world (EMBER_ACTION, HEARTBEAT, ...)
    ember/<mission>/drone/<id>/down        MAVLink frames world -> drone (EMBER_OBSERVATION, ...)
    ember/<mission>/drone/<id>/peer        payloads.encode_gossip_batch: EMBER_MAP_GOSSIP frames the drone
                                           broadcasts to the other drones (link.mode = gossip)
    ember/<mission>/world/tick             EMBER_TICK frames (the lockstep clock)
    ember/<mission>/world/snapshot         payloads.encode_snapshot bytes
    ember/<mission>/world/join             queryable: EMBER_JOIN_REQUEST in, EMBER_JOIN_REPLY out
    ember/<mission>/world/events           STATUSTEXT / EMBER_PAYLOAD_DROP / EMBER_FIRE_DETECTION frames
    ember/<mission>/world/status           JSON progress of the mission (one message per tick)
    ember/<mission>/world/config           queryable: the resolved config + episode seed (JSON)
    ember/<mission>/trainer/transitions    payloads.encode_transitions bytes
    ember/<mission>/trainer/policy         payloads.encode_policy bytes
    ember/<mission>/alive/drone/<id>       liveliness tokens
    ember/<mission>/alive/world
    ember/<mission>/alive/trainer
    ember/<mission>/alive/viewer/<id>      (id = any 1..250, chosen by the viewer)
    ember/<mission>/**                     everything of one mission (recorders)

Mission names are ``[A-Za-z0-9_-]+`` (at most 64 characters); drone ids are 1..250.  Builders raise
``ProtocolError("bad_key")`` / ``ProtocolError("out_of_range")``; :func:`parse` turns a concrete key back
into ``KeyInfo(mission, kind, id)``.
"""

from __future__ import annotations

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

_FIXED = {
    ("world", "tick"): WORLD_TICK,
    ("world", "snapshot"): WORLD_SNAPSHOT,
    ("world", "join"): WORLD_JOIN,
    ("world", "events"): WORLD_EVENTS,
    ("world", "status"): WORLD_STATUS,
    ("world", "config"): WORLD_CONFIG,
    ("world", "command"): WORLD_COMMAND,
    ("trainer", "transitions"): TRAINER_TRANSITIONS,
    ("trainer", "policy"): TRAINER_POLICY,
    ("alive", "world"): ALIVE_WORLD,
    ("alive", "trainer"): ALIVE_TRAINER,
}
_FIXED_PATH = {kind: path for path, kind in _FIXED.items()}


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


def drone_up(mission: str, drone_id: int) -> str:
    return f"{mission_prefix(mission)}/drone/{check_id(drone_id)}/up"


def drone_down(mission: str, drone_id: int) -> str:
    return f"{mission_prefix(mission)}/drone/{check_id(drone_id)}/down"


def drone_peer(mission: str, drone_id: int) -> str:
    return f"{mission_prefix(mission)}/drone/{check_id(drone_id)}/peer"


def drones_peer(mission: str) -> str:
    """Wildcard of every drone's gossip broadcasts (every drone process subscribes to this)."""
    return f"{mission_prefix(mission)}/drone/*/peer"


def drones_up(mission: str) -> str:
    """Wildcard of every drone's up channel (the world subscribes to this)."""
    return f"{mission_prefix(mission)}/drone/*/up"


def drones_down(mission: str) -> str:
    return f"{mission_prefix(mission)}/drone/*/down"


def world_tick(mission: str) -> str:
    return f"{mission_prefix(mission)}/world/tick"


def world_snapshot(mission: str) -> str:
    return f"{mission_prefix(mission)}/world/snapshot"


def world_join(mission: str) -> str:
    return f"{mission_prefix(mission)}/world/join"


def world_events(mission: str) -> str:
    return f"{mission_prefix(mission)}/world/events"


def world_status(mission: str) -> str:
    """JSON status of the world (tick, burning, burned, payload, seen, rates, rejected frames)."""
    return f"{mission_prefix(mission)}/world/status"


def world_command(mission: str) -> str:
    """Ground-station commands for the world (COMMAND_LONG frames, forwarded by `emberswarm mavlink`)."""
    return f"{mission_prefix(mission)}/world/command"


def world_config(mission: str) -> str:
    """Queryable: the world's resolved config, algorithm and episode seed as JSON (agents, trainer)."""
    return f"{mission_prefix(mission)}/world/config"


def trainer_transitions(mission: str) -> str:
    return f"{mission_prefix(mission)}/trainer/transitions"


def trainer_policy(mission: str) -> str:
    return f"{mission_prefix(mission)}/trainer/policy"


def alive_drone(mission: str, drone_id: int) -> str:
    return f"{mission_prefix(mission)}/alive/drone/{check_id(drone_id)}"


def alive_drones(mission: str) -> str:
    """Wildcard of all drone liveliness tokens."""
    return f"{mission_prefix(mission)}/alive/drone/*"


def alive_world(mission: str) -> str:
    return f"{mission_prefix(mission)}/alive/world"


def alive_trainer(mission: str) -> str:
    return f"{mission_prefix(mission)}/alive/trainer"


def alive_viewer(mission: str, viewer_id: int) -> str:
    return f"{mission_prefix(mission)}/alive/viewer/{check_id(viewer_id)}"


def alive_viewers(mission: str) -> str:
    """Wildcard of the liveliness tokens of recorders and viewers."""
    return f"{mission_prefix(mission)}/alive/viewer/*"


def alive_all(mission: str) -> str:
    return f"{mission_prefix(mission)}/alive/**"


def build(mission: str, kind: str, id: int | None = None) -> str:
    """The key of ``kind`` (one of the kind constants), the inverse of :func:`parse`."""
    if kind in _FIXED_PATH:
        if id is not None:
            raise ProtocolError("bad_key", f"{kind} takes no id")
        a, b = _FIXED_PATH[kind]
        return f"{mission_prefix(mission)}/{a}/{b}"
    builders = {DRONE_UP: drone_up, DRONE_DOWN: drone_down, DRONE_PEER: drone_peer, ALIVE_DRONE: alive_drone,
                ALIVE_VIEWER: alive_viewer}
    if kind not in builders:
        raise ProtocolError("bad_key", f"unknown key kind {kind!r}")
    if id is None:
        raise ProtocolError("bad_key", f"{kind} needs an id")
    return builders[kind](mission, id)


_DRONE_CHANNELS = {"up": DRONE_UP, "down": DRONE_DOWN, "peer": DRONE_PEER}


def _parse_id(text: str) -> int:
    if not _ID_RE.fullmatch(text):
        raise ProtocolError("bad_key", f"drone id {text!r} is not a canonical decimal")
    return check_id(int(text))


def parse(key: str) -> KeyInfo:
    """``KeyInfo(mission, kind, id)`` of a concrete key (no wildcards); ProtocolError otherwise."""
    if not isinstance(key, str):
        raise ProtocolError("bad_key", f"key must be str, got {type(key).__name__}")
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != ROOT:
        raise ProtocolError("bad_key", f"{key[:80]!r} is not under {ROOT}/<mission>/")
    mission = check_mission(parts[1])
    rest = parts[2:]
    if len(rest) == 2 and (rest[0], rest[1]) in _FIXED:
        return KeyInfo(mission, _FIXED[(rest[0], rest[1])], None)
    if len(rest) == 3 and rest[0] == "drone" and rest[2] in _DRONE_CHANNELS:
        return KeyInfo(mission, _DRONE_CHANNELS[rest[2]], _parse_id(rest[1]))
    if len(rest) == 3 and rest[0] == "alive" and rest[1] in ("drone", "viewer"):
        return KeyInfo(mission, ALIVE_DRONE if rest[1] == "drone" else ALIVE_VIEWER, _parse_id(rest[2]))
    raise ProtocolError("bad_key", f"{key[:80]!r} is not an EmberSwarm key")
