"""Shared helpers of the protocol tests."""

from __future__ import annotations

import random

import pytest
from telemetry_frames import battery_frame  # this folder is on sys.path (rootdir-less tests)

from emberswarm.bench.protocol import sample_observations
from protocol import constants as C
from protocol import messages as msgs
from protocol.codec import Encoder
from protocol.observation_codec import encode_action, encode_observation


def _local_position(enc: Encoder, time_boot_ms: int, x: int, y: int, cell_m: float) -> bytes:
    return enc.pack(msgs.M.MAVLink_local_position_ned_message(time_boot_ms, y * cell_m, x * cell_m, -30.0, 0.0, 0.0,
                                                               0.0))


def frame_pool(seed: int = 0, signing_key=None) -> list[bytes]:
    """Valid frames of every message kind we send (the seeds of the malformed-input tests)."""
    rng = random.Random(seed)
    obs = sample_observations(8, seed=seed)
    world = Encoder(C.SYSID_WORLD, signing_key=signing_key)
    frames = []
    for row in range(len(obs)):
        drone = row + 1
        vehicle = Encoder(drone, C.COMP_VEHICLE, signing_key=signing_key)
        agent = Encoder(drone, C.COMP_AGENT, signing_key=signing_key)
        frames += [
            encode_observation(obs, row, vehicle),
            encode_action(rng.randrange(2**32), rng.randrange(9), rng.randrange(2), rng.randrange(2**32), agent),
            msgs.heartbeat_frame(agent), msgs.heartbeat_frame(vehicle, mode=rng.randrange(4)),
            # LOCAL_POSITION_NED of cell (x, y) on 10 m cells, as the golden file was written (gcs.GroundView sends it)
            _local_position(vehicle, rng.randrange(2**32), rng.randrange(300), rng.randrange(300), 10.0),
            battery_frame(vehicle, rng.randrange(10001)),
            msgs.fire_detection_frame(vehicle, 5, 10, 10, 1 << 24, 3),
            msgs.payload_drop_frame(vehicle, 5, 10, 10, 2, 3, 4),
        ]
    frames += [
        msgs.statustext_frame(world, "episode 3 done"),
        msgs.join_request_frame(Encoder(C.SYSID_UNASSIGNED, signing_key=signing_key), 99, 1, 0, "host"),
        msgs.join_reply_frame(world, 99, 10, 300, 7, 0, 50),
        msgs.tick_frame(world, 10, 1, 1000, 50, 1),
    ]
    return frames


@pytest.fixture(scope="session")
def pool() -> list[bytes]:
    return frame_pool()


@pytest.fixture
def obs():
    return sample_observations(16, seed=3)


@pytest.fixture(scope="session")
def make_pool():
    return frame_pool
