"""The wire bytes of every message and payload we send, against a golden file written before issue 27's
refactor of the protocol (one spec per message): a change to any packer that moves one byte fails here.

Regenerate only for an intended change of the wire (and bump protocol.constants.PROTOCOL_VERSION):
``.venv/bin/python tests/protocol/test_golden_frames.py --write``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from telemetry_frames import copter_heartbeat_frame  # this folder is on sys.path

from protocol import constants as C
from protocol import messages as msgs
from protocol import payloads
from protocol.codec import Encoder, mavlink
from protocol.gcs import GeoOrigin, GroundView

GOLDEN = Path(__file__).resolve().parent / "golden_frames.json"
GEO = GeoOrigin(base_lat=45.65, base_lon=25.60, base_alt_m=600.0, cruise_alt_m=30.0, cell_size_m=10.0, base_x=8,
                base_y=8, tick_s=0.5, battery_full_v=16.8, battery_empty_v=13.2)


def _ground_station_frames() -> list[bytes]:
    """What `emberswarm mavlink` sends a ground station of two drones and the world, at two times."""
    view = GroundView(GEO)
    view.on_status({"tick": 5, "burning": 7, "burned": 30})
    for t, time_ms in ((5, 500), (6, 1000)):
        for drone, (x, y, mode, energy) in {1: (8 + t, 8, 0, 7500), 2: (20, 9 + t, 2, 120)}.items():
            msg = mavlink.MAVLink_ember_observation_message(t, x, y, 64, [0] * 25, [0] * 25, 0, 1 << 24, 0, 10,
                                                            energy, 0, mode, 0.0, [0] * 8)
            frame = Encoder(drone, C.COMP_VEHICLE).pack(msg)
            view.on_observation(mavlink.MAVLink(None).decode(bytearray(frame)), time_ms=time_ms)
    return view.interval(500) + view.interval(1000)


def _payloads() -> list[bytes]:
    rng = np.random.default_rng(7)
    obs = rng.random((3, 54), dtype=np.float32)
    t = payloads.Transitions(4, 9, obs, np.array([0, 3, 8]), np.array([0.5, -1.0, 2.0], dtype=np.float32),
                             obs[::-1].copy(), np.array([False, False, True]))
    policy = {"layers.0.weight": rng.random((4, 3), dtype=np.float32), "layers.0.bias": np.zeros(4, np.float32)}
    gossip = [msgs.map_gossip_frame(Encoder(3, C.COMP_AGENT), 12, 3, 1, 40, 41, 1 << 30)]
    return [payloads.encode_transitions(t), payloads.encode_policy(11, policy),
            payloads.encode_gossip_batch(gossip, over_bandwidth=2)]


def golden_frames(pool: list[bytes]) -> dict[str, str]:
    """Name -> hex of every frame and payload, unsigned (a signature's timestamp is the clock's); ``pool`` is
    conftest.frame_pool(0), the malformed-input tests' frames of every drone and world message."""
    world, drone = Encoder(C.SYSID_WORLD), Encoder(5, C.COMP_VEHICLE)
    extra = {
        "copter_heartbeat": copter_heartbeat_frame(drone, 6, True, 4),
        "map_gossip": msgs.map_gossip_frame(Encoder(5, C.COMP_AGENT), 77, 2, 3, 120, 130, (1 << 48) | 5),
        "statustext_full": msgs.statustext_frame(world, "x" * 50),
    }
    out = {f"pool[{i}]": f for i, f in enumerate(pool)}
    out.update(extra)
    out.update({f"ground_station[{i}]": f for i, f in enumerate(_ground_station_frames())})
    out.update({f"payload[{i}]": p for i, p in enumerate(_payloads())})
    return {k: bytes(v).hex() for k, v in out.items()}


def test_every_frame_and_payload_is_byte_for_byte_the_golden_one(make_pool):
    want = json.loads(GOLDEN.read_text())
    got = golden_frames(make_pool(0))
    assert got.keys() == want.keys()
    moved = [k for k in want if got[k] != want[k]]
    assert not moved, f"wire bytes changed for {moved[:10]} ({len(moved)} of {len(want)})"


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    from conftest import frame_pool  # run as a script: this folder is on sys.path

    GOLDEN.write_text(json.dumps(golden_frames(frame_pool(0)), indent=0) + "\n")
    print(f"wrote {GOLDEN}")
