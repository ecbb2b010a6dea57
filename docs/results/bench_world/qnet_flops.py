"""The shipped HG-MADQN network's forward pass in numpy on one BLAS thread, at the rows one world's RL
drones give a tick (25 of 50 at lambda = 0.5) and a batch of 16 and 64 such worlds: milliseconds and the
multiply-adds' rate.  Why a batch cannot amortise the network: its rate is already near this CPU's one-core
peak at one world's rows, and its work grows with the rows.

    .venv/bin/python docs/results/bench_world/qnet_flops.py > docs/results/bench_world/qnet_flops.json
"""

import json
import time

import numpy as np

from agent.learned import DEFAULT_MODEL, load_qnet
from core.threads import one_blas_thread

REPEATS = 50

net = load_qnet(DEFAULT_MODEL)
layers = [w.shape for w in net._wt]  # (in, out) of each layer
flops_per_row = net.flop_per_row
rows = {}
with one_blas_thread():
    for m in (25, 16 * 25, 64 * 25):
        x = np.random.default_rng(0).random((m, net.obs_dim), dtype=np.float32)
        for _ in range(3):
            net.q_values(x)
        t0 = time.perf_counter()
        for _ in range(REPEATS):
            net.q_values(x)
        s = (time.perf_counter() - t0) / REPEATS
        rows[str(m)] = {"ms": round(s * 1000, 3), "ms_per_25_rows": round(s * 1000 * 25 / m, 3),
                        "gflop_per_s": round(m * flops_per_row / s / 1e9, 1)}
print(json.dumps({"model": DEFAULT_MODEL.name, "layers_in_out": layers, "flop_per_row": flops_per_row,
                  "blas_threads": 1, "rows": rows}))
