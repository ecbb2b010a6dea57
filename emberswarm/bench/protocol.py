"""Protocol micro-benchmark: ``run_bench() -> dict`` (JSON-able); wired as ``emberswarm bench protocol``.

Measures, on one core in pure Python: encode+decode round trips per second of EMBER_OBSERVATION (one row
of a world Observations to a one-row Observations on the drone, through bytes) and EMBER_ACTION, the same
with signing on, the bulk per-tick observation encoder, and the bytes on the wire per drone per tick.
"""

from __future__ import annotations

import platform
import time

import numpy as np

from core.actions import MODE_LOST
from core.observation import Observations
from protocol import constants as C
from protocol.codec import Decoder, Encoder
from protocol.messages import heartbeat_frame
from protocol.observation_codec import (
    decode_action,
    decode_observation,
    encode_action,
    encode_observation,
    encode_observations,
)
from protocol.signing import SigningKey


def sample_observations(m: int = 50, grid: int = 300, seed: int = 0) -> Observations:
    """Random but valid observations of ``m`` drones (also used by the tests)."""
    rng = np.random.default_rng(seed)
    drones = rng.random((m, 7, 7)) < 0.05
    drones[:, 3, 3] = False
    return Observations(
        tick=int(rng.integers(0, 2**32)), grid=grid, drone_id=np.arange(1, m + 1, dtype=np.int64),
        x=rng.integers(0, grid, m), y=rng.integers(0, grid, m),
        rho_fire=rng.integers(0, 5001, (m, 5, 5)).astype(np.uint16),
        rho_cov=rng.integers(0, 5001, (m, 5, 5)).astype(np.uint16),
        seen=rng.random((m, 7, 7)) < 0.5, burning=rng.random((m, 7, 7)) < 0.1, drones=drones,
        payload=rng.integers(0, 41, m), energy=rng.integers(0, C.MAX_ENERGY + 1, m),
        cooldown=rng.integers(0, 6, m), mode=rng.integers(0, MODE_LOST + 1, m),  # what the world sets (not hold)
        reward=rng.normal(size=m).astype(np.float32), n_new=rng.integers(0, 26, (m, 8)))


def _rate(fn, seconds: float) -> float:
    n, t0 = 0, time.perf_counter()
    end = t0 + seconds
    while True:
        for _ in range(200):
            fn()
        n += 200
        now = time.perf_counter()
        if now >= end:
            return n / (now - t0)


def run_bench(seconds: float = 1.0) -> dict:
    obs = sample_observations()
    key = SigningKey.generate()
    world_enc = Encoder(7, C.COMP_VEHICLE)
    agent_enc = Encoder(7, C.COMP_AGENT)
    dec = Decoder(expected_sysid=7)
    s_world = Encoder(7, C.COMP_VEHICLE, signing_key=key)
    s_agent = Encoder(7, C.COMP_AGENT, signing_key=key)
    s_dec = Decoder(key, expected_sysid=7)
    row = 6  # drone 7
    tick = [0]

    def obs_rt():
        decode_observation(dec.decode(encode_observation(obs, row, world_enc)))

    def act_rt():
        tick[0] += 1
        decode_action(dec.decode(encode_action(tick[0], 3, 1, 12, agent_enc)))

    def obs_signed():
        decode_observation(s_dec.decode(encode_observation(obs, row, s_world)))

    def act_signed():
        tick[0] += 1
        decode_action(s_dec.decode(encode_action(tick[0], 3, 1, 12, s_agent)))

    encoders = {i: Encoder(i) for i in range(1, len(obs) + 1)}
    bulk = _rate(lambda: encode_observations(obs, encoders), seconds / 4) * len(obs)
    obs_frame = encode_observation(obs, row, Encoder(7))
    act_frame = encode_action(1, 3, 1, 12, Encoder(7, C.COMP_AGENT))
    hb = len(heartbeat_frame(Encoder(7, C.COMP_AGENT)))
    signed_extra = 13
    result = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "observation_roundtrips_per_s": round(_rate(obs_rt, seconds)),
        "action_roundtrips_per_s": round(_rate(act_rt, seconds)),
        "observation_roundtrips_per_s_signed": round(_rate(obs_signed, seconds / 2)),
        "action_roundtrips_per_s_signed": round(_rate(act_signed, seconds / 2)),
        "observation_bulk_encodes_per_s": round(bulk),
        "observation_decodes_per_s": round(_rate(lambda: decode_observation(dec.decode(obs_frame)), seconds / 2)),
        "bytes_observation_frame": len(obs_frame),
        "bytes_action_frame": len(act_frame),
        "bytes_heartbeat_frame": hb,
        "heartbeat_every_ticks": 10,
        # observation down + action up + a heartbeat from the agent every 10 ticks (1 Hz at 10 ticks/s)
        "bytes_per_drone_per_tick": len(obs_frame) + len(act_frame) + hb / 10,
        "bytes_per_drone_per_tick_signed": len(obs_frame) + len(act_frame) + hb / 10 + signed_extra * 2.1,
        "target_roundtrips_per_s": 50_000,
    }
    return result


# ---------------------------------------------------------------------------------------------- the command
FLAGS = ()


def command(args) -> dict:
    """`emberswarm bench protocol`: MAVLink encode / decode / sign of the project's messages."""
    return run_bench()
