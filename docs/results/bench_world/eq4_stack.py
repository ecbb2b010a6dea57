"""Eq. 4's compiled kernel alone on a batch's fields in mid-episode: 16 worlds of the default scenario
(300x300, 50 drones) flown 300 ticks by the heuristic, then each of the two stacks (rho_fire, rho_cov) advanced
one tick from that state, best of 20, with no deposits.  Run in a tree by its PYTHONPATH, so that two commits'
kernels time the same stack in one sitting:

    .venv/bin/python docs/results/bench_world/eq4_stack.py HEAD > docs/results/bench_world/eq4_stack_HEAD.json
    mkdir /tmp/ref && git archive REF | tar -x -C /tmp/ref && PYTHONPATH=/tmp/ref .venv/bin/python \
        docs/results/bench_world/eq4_stack.py REF > docs/results/bench_world/eq4_stack_REF.json

(the argument only labels the output).  The same ``result_sha256`` in both: the same bits.
Only APIs both trees of issue 25's sessions have: world.engine.BatchEngine and warm_kernels,
core.pheromone.diffuse_evaporate_stack (the compiled kernel's one call for a stack).
"""

import hashlib
import json
import sys
import time

import numpy as np

from agent.heuristic import HeuristicPolicy
from core.config import load
from core.pheromone import compiled_kernels, diffuse_evaporate_stack
from world.engine import BatchEngine, warm_kernels

WORLDS, TICKS, REPEATS = 16, 300, 20

cfg = load(None, {})
warm_kernels()
assert compiled_kernels() is not None, "numba's kernels are not loaded: this times the compiled one"
engine = BatchEngine(cfg, list(range(WORLDS)))
policy = HeuristicPolicy(cfg)
obs = engine.observe()
for _ in range(TICKS):
    engine.tick(lambda o, s: policy.act(o, s), obs=obs)
    obs = engine.observe()

p, w = cfg.pheromone, engine.worlds
out = {"tree": sys.argv[1] if len(sys.argv) > 1 else None, "worlds": WORLDS, "grid": cfg.world.grid,
       "ticks_before": TICKS, "repeats": REPEATS, "fields": {}}
no_cells, no_amounts, starts = np.zeros(0, np.int64), np.zeros(0, np.float32), np.zeros(WORLDS + 1, np.int64)
for i, (name, mu, evap) in enumerate((("rho_fire", p.mu_fire, p.evap_fire), ("rho_cov", p.mu_cov, p.evap_cov))):
    stack, boxes = getattr(w, name), w.field_boxes()[i]
    best, digest = float("inf"), None
    for _ in range(REPEATS):
        f, b = stack.copy(), boxes.copy()
        t0 = time.perf_counter()
        diffuse_evaporate_stack(f, b, no_cells, no_amounts, starts, mu, evap, p.cap, p.boundary == "reflecting")
        best = min(best, time.perf_counter() - t0)
        digest = hashlib.sha256(f.tobytes() + b.tobytes()).hexdigest()
    cells = int(sum((b[1] - b[0] + 1) * (b[3] - b[2] + 1) for b in boxes if b[1] >= b[0]))
    out["fields"][name] = {"ms": round(best * 1e3, 4), "box_cells": cells,
                           "ns_per_box_cell": round(best * 1e9 / max(cells, 1), 3), "result_sha256": digest}
print(json.dumps(out, indent=1))
