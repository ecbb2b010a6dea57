"""What the ground-station tests (test_gcs, test_gcs_vehicle) build their views from: a geo origin, drones'
observation frames, a ground station's messages, and a parser of what a view sends."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavcommon

from protocol import constants as C
from protocol.codec import Encoder, mavlink
from protocol.gcs import GeoOrigin

GEO = GeoOrigin(base_lat=45.65, base_lon=25.60, base_alt_m=600.0, cruise_alt_m=30.0, cell_size_m=10.0, base_x=8,
                base_y=8, tick_s=0.5, battery_full_v=16.8, battery_empty_v=13.2)
GCS_SYSTEM, GCS_COMPONENT = 255, 190  # the ground station's own ids (QGroundControl's)


def decode_all(frames: list[bytes]) -> list:
    """Every message of ``frames`` as pymavlink's common dialect parses them, in order."""
    mav = mavcommon.MAVLink(None)
    out = []
    for f in frames:
        out += mav.parse_buffer(f) or []
    return out


def observation(drone: int, tick: int, x: int, y: int, mode: int = 0, payload: int = 10, energy: int = 9000,
                burning: int = 0):
    """Drone ``drone``'s EMBER_OBSERVATION, decoded as the bridge receives it."""
    msg = mavlink.MAVLink_ember_observation_message(tick, x, y, 64, [0] * 25, [0] * 25, 0, burning, 0, payload,
                                                    energy, 0, mode, 0.0, [0] * 8)
    return mavlink.MAVLink(None).decode(bytearray(Encoder(drone, C.COMP_VEHICLE).pack(msg)))


def from_gcs(msg):
    """``msg`` as the bridge decodes it from a ground station."""
    return mavlink.MAVLink(None).decode(bytearray(Encoder(GCS_SYSTEM, GCS_COMPONENT).pack(msg)))
