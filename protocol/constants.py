"""Every protocol-wide number in one place: system/component ids, message id range, versions, limits.

MAVLink system id = drone id.  MAVLink allows system ids 1..255 per network, so one mission holds at
most 250 drones (ids 1..250); 251..254 are the fixed non-drone processes below and 255 is left to a
ground-control station, as MAVLink convention has it.  0 is the MAVLink broadcast id, never a source.
"""

from __future__ import annotations

from core.actions import MODE_NAMES, STAY
from core.observation import ENERGY_QUANTUM
from protocol import dialect

_M = dialect.load()  # the module mavgen generated from emberswarm.xml: its message ids and enums

PROTOCOL_VERSION = 1  # bump on any incompatible change of emberswarm.xml or payloads.py

DRONE_ID_MIN = 1
DRONE_ID_MAX = 250  # MAVLink's own limit (system ids are uint8) minus our fixed ids

SYSID_WORLD = 251  # the world server (ticks, join replies, snapshots)
SYSID_TRAINER = 252  # the trainer (policy weights)
SYSID_VIEWER = 253  # recorders and viewers (read only; send heartbeats at most)
SYSID_UNASSIGNED = 254  # a process that has not joined yet (EMBER_JOIN_REQUEST)
SYSID_GCS = 255  # a human ground-control station (MAVLink convention)

# Component ids (MAVLink's MAV_COMPONENT values).  The world simulates each drone's autopilot, so the
# frames it sends about drone i carry system i, component COMP_VEHICLE; the drone's policy process is
# the onboard computer of that drone and sends with system i, component COMP_AGENT.
COMP_VEHICLE = 1  # MAV_COMP_ID_AUTOPILOT1
COMP_AGENT = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
COMP_SERVICE = 1  # world / trainer / viewer processes
# The world as ground stations see it (protocol.gcs): not component 1, which MAVSDK and QGroundControl take
# for an autopilot whatever the heartbeat's type says (MAVSDK attached to the world instead of a drone).
COMP_WORLD_GCS = 190  # MAV_COMP_ID_MISSIONPLANNER: a ground-station component, as the world's MAV_TYPE_GCS says

# Private message id range of emberswarm.xml (checked against every dialect pymavlink ships).
MSG_ID_FIRST = 43000
MSG_ID_LAST = 43099

MSG_OBSERVATION = _M.MAVLINK_MSG_ID_EMBER_OBSERVATION
MSG_ACTION = _M.MAVLINK_MSG_ID_EMBER_ACTION
MSG_FIRE_DETECTION = _M.MAVLINK_MSG_ID_EMBER_FIRE_DETECTION
MSG_PAYLOAD_DROP = _M.MAVLINK_MSG_ID_EMBER_PAYLOAD_DROP
MSG_JOIN_REQUEST = _M.MAVLINK_MSG_ID_EMBER_JOIN_REQUEST
MSG_JOIN_REPLY = _M.MAVLINK_MSG_ID_EMBER_JOIN_REPLY
MSG_TICK = _M.MAVLINK_MSG_ID_EMBER_TICK
MSG_MAP_GOSSIP = _M.MAVLINK_MSG_ID_EMBER_MAP_GOSSIP

# EMBER_ROLE, EMBER_JOIN_STATUS and EMBER_TICK_FLAGS of the XML
ROLE_DRONE, ROLE_TRAINER, ROLE_VIEWER = _M.EMBER_ROLE_DRONE, _M.EMBER_ROLE_TRAINER, _M.EMBER_ROLE_VIEWER
JOIN_OK, JOIN_FULL = _M.EMBER_JOIN_STATUS_OK, _M.EMBER_JOIN_STATUS_FULL
JOIN_BAD_VERSION, JOIN_ID_TAKEN = _M.EMBER_JOIN_STATUS_BAD_VERSION, _M.EMBER_JOIN_STATUS_ID_TAKEN
JOIN_BAD_ROLE = _M.EMBER_JOIN_STATUS_BAD_ROLE
JOIN_STATUS_NAMES = {value: e.name.removeprefix("EMBER_JOIN_STATUS_")
                     for value, e in _M.enums["EMBER_JOIN_STATUS"].items() if not e.name.endswith("_ENUM_END")}
TICK_EPISODE_END, TICK_RESET = _M.EMBER_TICK_FLAGS_EPISODE_END, _M.EMBER_TICK_FLAGS_RESET

MAX_MOVE = STAY
MAX_MODE = len(MODE_NAMES) - 1
MAX_ENERGY = round(1.0 / ENERGY_QUANTUM)  # battery 100 % in ENERGY_QUANTUM steps
GRID_MIN = 8
GRID_MAX = 4096
MASK_BITS = 49  # 7 x 7
MAX_MAVLINK_PAYLOAD = 255

# A policy's version (the trainer's updates + 1) may rise by at most this much from one accepted policy to the
# next: far above what a trainer learns between two of its publications (a few hundred updates a second at
# most on the paper's network), far below a forger's 2**40 that would freeze every later real update.
POLICY_VERSION_STEP_MAX = 1_000_000
POLICY_VERSION_MAX = 2**32 - 1  # EMBER_ACTION.policy_version is a uint32: a higher version could not be flown
