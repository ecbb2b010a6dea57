"""Every protocol-wide number in one place: system/component ids, message id range, versions, limits.

MAVLink system id = drone id.  MAVLink allows system ids 1..255 per network, so one mission holds at
most 250 drones (ids 1..250); 251..254 are the fixed non-drone processes below and 255 is left to a
ground-control station, as MAVLink convention has it.  0 is the MAVLink broadcast id, never a source.
"""

from __future__ import annotations

from core.actions import MODE_LOST, STAY
from core.observation import ENERGY_QUANTUM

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

# Private message id range of emberswarm.xml (checked against every dialect pymavlink ships).
MSG_ID_FIRST = 43000
MSG_ID_LAST = 43099

MSG_OBSERVATION = 43000
MSG_ACTION = 43001
MSG_DEPOSIT = 43002
MSG_FIRE_DETECTION = 43003
MSG_PAYLOAD_DROP = 43004
MSG_JOIN_REQUEST = 43005
MSG_JOIN_REPLY = 43006
MSG_TICK = 43007
MSG_MAP_GOSSIP = 43008

MAX_MOVE = STAY
MAX_MODE = MODE_LOST
MAX_ENERGY = round(1.0 / ENERGY_QUANTUM)  # battery 100 % in ENERGY_QUANTUM steps
GRID_MIN = 8
GRID_MAX = 4096
DEPOSIT_SLOTS = 32
MASK_BITS = 49  # 7 x 7
MAX_MAVLINK_PAYLOAD = 255
