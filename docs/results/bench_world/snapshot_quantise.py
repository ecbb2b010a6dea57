"""The world node's snapshot at 1000 x 1000 (250 drones, heuristic, tick 150): its fields quantised inside their
kept boxes (WorldNode._snapshot) against the encoder quantising both whole float fields, the same bytes.

    .venv/bin/python docs/results/bench_world/snapshot_quantise.py > docs/results/bench_world/snapshot_quantise.json
"""

import json
import time

import numpy as np

from agent.heuristic import HeuristicPolicy
from core.config import load
from nodes.world import WorldNode
from protocol import payloads
from world.sensing import observe
from world.state import init_state
from world.step import step

ROUNDS, CALLS = 3, 10

cfg = load("docs/results/record_cost/250_drones.toml", {"world": {"grid": 1000, "ticks": 150}})
state, policy = init_state(cfg, 7), HeuristicPolicy(cfg)
for _ in range(cfg.world.ticks):
    state, _ = step(state, policy.act(observe(state), 7), 7, inplace=True)
node, alive = WorldNode(cfg, "heuristic"), np.flatnonzero(state.alive)


def whole_fields() -> bytes:
    return payloads.encode_snapshot(payloads.Snapshot(
        state.tick, state.grid, state.cells, state.rho_fire, state.rho_cov, state.seen,
        (alive + 1).astype(np.int64), np.stack([state.x[alive], state.y[alive]], axis=1)))


def in_boxes() -> bytes:
    return node._snapshot(state)


ms: dict[str, list[float]] = {"whole_fields": [], "in_boxes": []}
for _ in range(ROUNDS):
    for name, make in (("whole_fields", whole_fields), ("in_boxes", in_boxes)):
        t0 = time.perf_counter()
        for _ in range(CALLS):
            make()
        ms[name].append(round((time.perf_counter() - t0) / CALLS * 1000, 2))
print(json.dumps({"grid": 1000, "drones": 250, "tick": state.tick, "field_boxes": state.field_boxes.tolist(),
                  "same_bytes": whole_fields() == in_boxes(), "ms_per_snapshot": ms}))
