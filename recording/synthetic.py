"""A synthetic mission made of real protocol frames (for tests, the benchmark and demos).

No world server: drones random-walk on a small grid while a fire spreads in a disc; the frames are built
with the protocol encoders (EMBER_TICK, EMBER_OBSERVATION, EMBER_ACTION, HEARTBEAT, STATUSTEXT,
EMBER_PAYLOAD_DROP, snapshots, JSON status) exactly as the world and the agents would send them.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator

import numpy as np

from core.observation import Observations
from protocol import constants as C
from protocol import keys, messages
from protocol.codec import Encoder
from protocol.observation_codec import encode_action, encode_observation
from protocol.payloads import Snapshot, encode_snapshot


def _obs(tick: int, grid: int, drone: int, x: int, y: int, mode: int, payload: int) -> Observations:
    one = np.ones(1, dtype=np.int64)
    z5 = np.zeros((1, 5, 5), dtype=np.uint16)
    z7 = np.zeros((1, 7, 7), dtype=bool)
    return Observations(tick=tick, grid=grid, drone_id=one * drone, x=one * x, y=one * y, rho_fire=z5 + tick % 50,
                        rho_cov=z5.copy(), seen=~z7, burning=z7.copy(), drones=z7.copy(), payload=one * payload,
                        energy=one * 9000, cooldown=one * 0, mode=one * mode,
                        reward=np.zeros(1, dtype=np.float32), n_new=np.zeros((1, 8), dtype=np.int64))


def mission_frames(mission: str = "synthetic", drones: int = 4, ticks: int = 10, grid: int = 32,
                   snapshot_every: int = 5, seed: int = 0, status: bool = True,
                   events: bool = True) -> Iterator[tuple[str, bytes]]:
    """(key, payload) in the order a world would publish them, tick by tick."""
    rng = np.random.default_rng(seed)
    world = Encoder(C.SYSID_WORLD, C.COMP_SERVICE)
    vehicles = {d: Encoder(d, C.COMP_VEHICLE) for d in range(1, drones + 1)}
    agents = {d: Encoder(d, C.COMP_AGENT) for d in range(1, drones + 1)}
    xy = rng.integers(0, grid, size=(drones, 2))
    payload = np.full(drones, 10)
    yy, xx = np.mgrid[0:grid, 0:grid]
    k_tick, k_snap, k_events, k_status = (keys.world_tick(mission), keys.world_snapshot(mission),
                                          keys.world_events(mission), keys.world_status(mission))
    used = 0
    for t in range(ticks):
        last = t == ticks - 1
        yield k_tick, messages.tick_frame(world, t, 0, t * 100, drones, 1 if last else 0)
        for i, d in enumerate(range(1, drones + 1)):
            mode = (t // 3 + i) % 4
            yield keys.drone_down(mission, d), encode_observation(
                _obs(t, grid, d, int(xy[i, 0]), int(xy[i, 1]), mode, int(payload[i])), 0, vehicles[d])
            if t % 5 == 0:
                yield keys.drone_down(mission, d), messages.heartbeat_frame(vehicles[d], mode)
        for d in range(1, drones + 1):
            yield keys.drone_up(mission, d), encode_action(t, int(rng.integers(0, 9)), 0, 0, agents[d])
        xy = np.clip(xy + rng.integers(-1, 2, size=xy.shape), 0, grid - 1)
        if events and t % 4 == 2:
            d = 1 + t % drones
            payload[d - 1] = max(payload[d - 1] - 1, 0)
            used += 1
            yield k_events, messages.payload_drop_frame(vehicles[d], t, int(xy[d - 1, 0]), int(xy[d - 1, 1]), 1,
                                                        int(payload[d - 1]), 3)
        if events and t == 1:
            yield k_events, messages.statustext_frame(world, "fire detected", 4)
        r = 2 + t
        dist = np.hypot(xx - grid / 2, yy - grid / 2)
        state = np.where(dist < r - 3, 3, np.where(dist < r, 2, 1)).astype(np.uint8)
        if snapshot_every and (t % snapshot_every == 0 or last):
            rho = np.clip(50_000 - dist * 2000, 0, 65535).astype(np.uint16)
            yield k_snap, encode_snapshot(Snapshot(t, grid, state, rho, rho[::-1].copy(), dist < r + 2,
                                                   np.arange(1, drones + 1), xy.copy()))
        if status:
            yield k_status, json.dumps({"tick": t, "ticks": ticks, "burning": int((state == 2).sum()),
                                        "burned": int((state == 3).sum()), "payload": used,
                                        "seen": round(float((dist < r + 2).mean()), 4), "drones": drones,
                                        "ticks_per_s": 10.0, "missed": 0, "late": 0, "rejected": 0, "lost": 0,
                                        "policy_version": 0, "end": last}).encode()


def matching(pub) -> bool:
    st = pub.matching_status
    return bool(getattr(st, "matching", st))


def wait_matching(session, key: str, timeout: float = 10.0) -> bool:
    """Wait until a subscriber matching ``key`` is known to ``session`` (the recorder/viewer is up)."""
    pub = session.declare_publisher(key)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if matching(pub):
                return True
            time.sleep(0.05)
        return False
    finally:
        pub.undeclare()


def publish(session, frames, hz: float = 0.0, publishers: dict | None = None, block: bool = True) -> int:
    """Put ``frames`` on ``session``; ``hz`` > 0 paces by EMBER_TICK frames.  Returns the number put.
    ``block``: congestion control BLOCK (no drops in Zenoh's queues, the wire's default for data is DROP)."""
    import zenoh

    pubs = {} if publishers is None else publishers
    cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
    n = 0
    t0 = time.perf_counter()
    ticks = 0
    for key, data in frames:
        if hz > 0 and key.endswith("/world/tick"):
            due = t0 + ticks / hz
            ticks += 1
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        pub = pubs.get(key)
        if pub is None:
            pub = pubs[key] = session.declare_publisher(key, congestion_control=cc)
        pub.put(data)
        n += 1
    return n
