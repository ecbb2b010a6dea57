"""`emberswarm bench envelope`: what the payload envelope (protocol/envelope.py) costs.

- ``seal_open``: microseconds to seal and to open each payload a mission sends, at its real size (the world's
  status and a 300 x 300 snapshot of 250 drones, the shipped network's weights, a batch of transitions, a gossip
  batch);
- ``trainer_online``: the online trainer's throughput (transitions into the replay and the updates they are
  due, ``TrainerNode._on_transitions`` + ``_drain`` on the config's network) with sealed batches against bare
  ones, in alternating rounds in this process after a warm-up pair; ``drop_pct`` is the paired drop, and
  ``envelope_share_pct`` the receiving callback's extra time when sealed as a share of a sealed round.

The tick rate of whole missions with and without envelopes is `emberswarm bench distributed --envelope`.
"""

from __future__ import annotations

import json
import tempfile
import time
from statistics import median
from types import SimpleNamespace

import numpy as np

from agent.learned import DEFAULT_MODEL
from agent.qnetwork import NumpyQNetwork
from core import config as config_mod
from core.config import Config
from core.observation import OBS_DIMS
from emberswarm.stats import paired_drop_pct
from nodes.world import SNAPSHOT_EVERY
from protocol import constants as C
from protocol import keys, messages, payloads
from protocol.codec import Encoder
from protocol.envelope import PayloadAuth
from protocol.signing import SigningKey

from ..flags import CONFIG, flag

M = "bench"
SENDERS = 50  # drones streaming transitions
BATCH = 32  # the agent's default transitions per batch


def _payloads(grid: int = 300, drones: int = 250) -> dict[str, tuple[str, bytes]]:
    """Each payload kind's key and a payload of a mission's size."""
    rng = np.random.default_rng(0)
    status = json.dumps({"tick": 123, "ticks": 600, "burning": 412, "burned": 3021, "payload": 77, "seen": 0.41,
                         "drones": drones, "ticks_per_s": 12.5, "missed": 0, "late": 0, "rejected": 0, "lost": 0,
                         "policy_version": 0, "end": False}).encode()
    snap = payloads.encode_snapshot(payloads.Snapshot(
        123, grid, rng.integers(0, 4, (grid, grid)).astype(np.uint8), rng.random((grid, grid)),
        rng.random((grid, grid)), rng.random((grid, grid)) < 0.5, np.arange(1, drones + 1),
        rng.integers(0, grid, (drones, 2))))
    policy = payloads.encode_policy(1, NumpyQNetwork.load(DEFAULT_MODEL).arrays())
    width = OBS_DIMS["guided"]
    obs = rng.random((BATCH, width), dtype=np.float32)
    transitions = payloads.encode_transitions(payloads.Transitions(
        7, 1, obs, rng.integers(0, 8, BATCH), rng.random(BATCH, dtype=np.float32), obs, np.zeros(BATCH, dtype=bool)))
    enc = Encoder(7, C.COMP_AGENT)
    gossip = payloads.encode_gossip_batch([messages.map_gossip_frame(enc, 123, 7, 0, 10, 20, 1) for _ in range(16)])
    return {"status": (keys.world_status(M), status), "snapshot": (keys.world_snapshot(M), snap),
            "policy": (keys.trainer_policy(M), policy), "transitions": (keys.trainer_transitions(M), transitions),
            "gossip": (keys.drone_peer(M, 7), gossip)}


def seal_open_costs(repeats: int = 50, grid: int = 300, drones: int = 250) -> dict:
    """Median microseconds to seal and to open each payload kind (a snapshot of ``grid`` and ``drones``), and
    its bytes."""
    key = SigningKey.generate()
    out = {}
    for kind, (k, payload) in _payloads(grid, drones).items():
        sealer, opener = PayloadAuth(key).sealer(C.SYSID_WORLD), PayloadAuth(key)
        reps = max(3, repeats if len(payload) < 1_000_000 else repeats // 10)
        seal_s, open_s = [], []
        for _ in range(reps):
            t0 = time.perf_counter()
            data = sealer.seal(k, payload)
            t1 = time.perf_counter()
            opener.open(k, data)
            seal_s.append(t1 - t0)
            open_s.append(time.perf_counter() - t1)
        out[kind] = {"bytes": len(payload), "seal_us": round(1e6 * median(seal_s), 1),
                     "open_us": round(1e6 * median(open_s), 1)}
    return out


def world_seal_ms_per_tick(grid: int, drones: int, repeats: int = 20) -> dict:
    """The work the envelope adds to the world's tick: one status sealed every tick and one snapshot every
    ``SNAPSHOT_EVERY`` ticks (nodes/world.py), measured here on payloads of this grid and swarm.  The world's
    loop is the mission's critical path; an agent of a heuristic mission seals nothing."""
    costs = seal_open_costs(repeats, grid, drones)
    per_tick_us = costs["status"]["seal_us"] + costs["snapshot"]["seal_us"] / SNAPSHOT_EVERY
    return {"snapshot_bytes": costs["snapshot"]["bytes"], "snapshot_every": SNAPSHOT_EVERY,
            "status_seal_us": costs["status"]["seal_us"], "snapshot_seal_us": costs["snapshot"]["seal_us"],
            "world_seal_ms_per_tick": round(per_tick_us / 1000.0, 3)}


def _batches(obs_dim: int, n: int, key: SigningKey | None) -> list[bytes]:
    """``n`` transition batches of ``SENDERS`` drones in turn, each sealed by its drone (bare without ``key``)."""
    rng = np.random.default_rng(1)
    sealers = {d: PayloadAuth(key).sealer(d) for d in range(1, SENDERS + 1)}
    out = []
    for i in range(n):
        d = 1 + i % SENDERS
        obs = rng.random((BATCH, obs_dim), dtype=np.float32)
        t = payloads.Transitions(d, 1, obs, rng.integers(0, 8, BATCH), rng.random(BATCH, dtype=np.float32), obs,
                                 np.zeros(BATCH, dtype=bool))
        out.append(sealers[d].seal(keys.trainer_transitions(M), payloads.encode_transitions(t)))
    return out


def trainer_online(cfg: Config, rounds: int = 3, batches: int = 200) -> dict:
    """Transitions per second through the online trainer, sealed against bare, ``rounds`` alternating pairs."""
    from nodes.trainer import TrainerNode

    key = SigningKey.generate()
    rates: dict[bool, list[float]] = {False: [], True: []}
    receiving: dict[bool, list[tuple[float, float]]] = {False: [], True: []}  # (receiving s, round s)
    with tempfile.TemporaryDirectory(prefix="ember-bench-envelope-") as tmp:
        for r in range(-1, rounds):  # round -1 warms torch up (its first updates are slower) and is not kept
            for sealed in ((False, True) if r % 2 == 0 else (True, False)):
                node = TrainerNode(tmp, cfg=cfg, mission=M, log=lambda msg: None)
                node.auth = PayloadAuth(key if sealed else None)
                dqn = node._dqn(cfg)
                for b in _batches(dqn.obs_dim, cfg.train.learning_starts // BATCH + 1, None):
                    node._add(dqn, None, b)  # the replay past learning_starts: every round trains
                node.received = 0
                feed = [SimpleNamespace(key_expr=keys.trainer_transitions(M), payload=SimpleNamespace(
                    to_bytes=lambda b=b: b)) for b in _batches(dqn.obs_dim, batches, key if sealed else None)]
                receive_s = 0.0
                t0 = time.perf_counter()
                for sample in feed:
                    t1 = time.perf_counter()
                    node._on_transitions(sample)  # where the envelope is opened
                    receive_s += time.perf_counter() - t1
                    while not node.inbox.empty():
                        node._drain(dqn, node.inbox.get_nowait(), budget=float("inf"))
                elapsed = time.perf_counter() - t0
                if node.received != batches * BATCH:
                    raise RuntimeError(f"bench envelope: {node.received} transitions taken of {batches * BATCH} "
                                       f"(refused: {dict(node.auth.rejected)})")
                if r >= 0:
                    rates[sealed].append(batches * BATCH / elapsed)
                    receiving[sealed].append((receive_s, elapsed))
                obs_dim = dqn.obs_dim

    return {"order": "alternating, round 0 bare first, after a warm-up pair not kept", "batches_per_round": batches,
            "batch": BATCH, "senders": SENDERS, "obs_dim": obs_dim, "hidden": list(cfg.train.hidden),
            "transitions_per_s_bare": [round(x, 1) for x in rates[False]],
            "transitions_per_s_sealed": [round(x, 1) for x in rates[True]],
            **paired_drop_pct(rates[False], rates[True]),
            # the receiving callback's own time, sealed minus bare, as a share of a sealed round: the envelope's
            # work on the trainer, free of the training's round-to-round noise that the paired drop carries
            "receive_ms_bare": [round(1000 * a, 2) for a, _ in receiving[False]],
            "receive_ms_sealed": [round(1000 * a, 2) for a, _ in receiving[True]],
            "envelope_share_pct": [round(100.0 * (a - b) / e, 3) for (a, e), (b, _)
                                   in zip(receiving[True], receiving[False], strict=True)]}


def run_bench(cfg: Config, repeats: int = 3) -> dict:
    return {"seal_open": seal_open_costs(), "trainer_online": trainer_online(cfg, rounds=max(2, repeats))}


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (CONFIG, flag("--repeats", type=int, default=1, help="rounds of the online trainer with and without it"))


def command(args) -> dict:
    """`emberswarm bench envelope`: sealing and opening each payload; the online trainer with and without it."""
    return run_bench(config_mod.load(args.config), repeats=args.repeats)
