"""`emberswarm bench collect --batch 1,4,16`: transitions per second of `train`'s experience collection, B
training episodes collected at once (train --batch, train.collect_batch), each B against B = 1 in the same run;
with ``--against REF`` also the collection of an earlier commit, one episode at a time, the way it trained.

Only the collection is timed: the episodes fly the fusion policy of a fresh network at epsilon = eps_start
and fill the replay buffer, with no update (``run_training_batch(..., learn=False)``), since an update's cost
does not depend on B (the DQN update is `bench trainer`'s).  Each measurement is a fresh process (the
earlier tree's code runs under its own ``PYTHONPATH``, taken from git history as `bench experiment` takes
it), one BLAS thread as in `train --seeds`' sweeps, warmed with a 3-tick episode; its seconds count the
episodes only, their worlds' set-up included.  The replay buffer's pages are touched before the clock
starts, as in a training run once its buffer has been filled: a fresh buffer's first touch of a page costs a
kernel fault (with numpy's huge-page advice on a machine whose huge pages must be compacted first, about a
microsecond a transition), paid once a run, which B = 16 would otherwise pay on 16 times the rows of B = 1
within its timed episodes.  Round r collects training episodes 100 r + k, k < B, of
training seed ``seed``; the order of the sizes and trees reverses from round to round.
``identical_at_batch_1``: B = 1 here and at REF filled the replay buffer with the same bits in every round
(what the same learning curve needs); ``ratio_per_batch_rounds``: each round's rate over that round's REF, and
``ratio_per_batch_paired_median`` their median.  ``network``: the ceiling the network's products set on this tree's
collection (emberswarm.bench.ceiling; its rows per transition, the one-thread product rate measured each round in
this process, the best kept), its ``ratio_ceiling`` against B = 1 and, with ``--against``, against that commit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from core.config import ConfigError
from core.threads import one_blas_thread

from ..flags import CONFIG, DRONES, GRID, TICKS, flag
from . import batch_sizes
from .ceiling import blas_peak_gflop_per_s, network_ceiling
from .experiment import REPO, _export

# One measurement, run in a fresh process in either tree: only APIs both have (run_training_episode for
# B = 1, the way the earlier code collected; run_training_batch for B > 1).
_COLLECT = r"""
import hashlib, json, sys, time
from agent.learned import FusionPolicy
from core.config import load
from core.observation import OBS_DIMS
from core.threads import one_blas_thread
from trainer import train as T
from trainer.dqn import DQN

config, overrides, seed, first, size = json.loads(sys.argv[1])
cfg = load(config, overrides)
tc = cfg.train
with one_blas_thread():
    dqn = DQN(tc, seed=seed, obs_dim=OBS_DIMS[cfg.observation.kind], policy=cfg.policy)
    if hasattr(T, "collection_policy"):  # train's own; an earlier tree built it here
        policy = T.collection_policy(cfg, dqn, tc.eps_start)
    else:
        lam = tc.fusion_lambda if tc.collect == "hg" else 1.0
        policy = FusionPolicy(cfg, dqn.numpy_policy(), lam, tc.eps_start, keep_heuristic_move=tc.margin > 0)
    T.run_training_episode(cfg.replace(world={"ticks": 3}), dqn, policy, T.training_seed(seed, 10**6),
                           margin=tc.margin, learn=False)
    dqn = DQN(tc, seed=seed, obs_dim=OBS_DIMS[cfg.observation.kind], policy=cfg.policy)
    for name in ("obs", "next_obs", "action", "reward", "done"):  # touch the zero pages: a run's steady state
        getattr(dqn.replay, name).fill(0)
    seeds = [T.training_seed(seed, first + k) for k in range(size)]
    rows = getattr(policy.qnet, "rows_evaluated", None)  # None in a tree without the counter
    start = time.perf_counter()
    if size == 1:
        T.run_training_episode(cfg, dqn, policy, seeds[0], margin=tc.margin, learn=False)
    else:
        T.run_training_batch(cfg, dqn, policy, seeds, margin=tc.margin, learn=False)
    seconds = time.perf_counter() - start
r = dqn.replay
digest = hashlib.sha256()
for name in ("obs", "action", "reward", "next_obs", "expert"):
    digest.update(getattr(r, name)[:r.size].tobytes())
net = policy.qnet
network = {} if rows is None else {"rows": net.rows_evaluated - rows, "flop_per_row": net.flop_per_row}
print(json.dumps({"seconds": seconds, "transitions": int(r.added), "digest": digest.hexdigest(), **network}))
"""


def _measure(tree: Path, config: str | None, overrides: dict, seed: int, first: int, size: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.run([sys.executable, "-c", _COLLECT, json.dumps([config, overrides, seed, first, size])],
                          cwd=tree, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"collection of {size} episodes in {tree} failed ({proc.returncode}): "
                           f"{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run_collect_bench(config: str | None, overrides: dict, sizes: list[int], repeats: int = 3, seed: int = 1,
                      against: str | None = None) -> dict:
    """Transitions per second of the collection per batch size (median over ``repeats`` rounds) and, with
    ``against``, of that commit's one-episode collection in the same rounds."""
    if repeats < 1:
        raise ConfigError(f"--repeats {repeats} must be at least 1")
    with tempfile.TemporaryDirectory(prefix="bench-collect-") as tmp:
        commit = _export(against, Path(tmp) / "before") if against else None
        rates: dict[int, list[float]] = {b: [] for b in sizes}
        before_rates: list[float] = []
        counts: dict[int, int] = {}
        same: list[bool] = []
        rows = transitions = 0
        flop_per_row = None
        peak = 0.0
        for r in range(repeats):
            runs = [("this", b) for b in sizes] + ([("before", 1)] if against else [])
            digests: dict[tuple[str, int], str] = {}
            for name, b in (runs if r % 2 == 0 else runs[::-1]):
                tree = REPO if name == "this" else Path(tmp) / "before"
                m = _measure(tree, config, overrides, seed, 100 * r, b)
                (rates[b] if name == "this" else before_rates).append(m["transitions"] / m["seconds"])
                digests[name, b] = m["digest"]
                if name == "this":
                    counts[b] = m["transitions"]
                    rows += m["rows"]
                    transitions += m["transitions"]
                    flop_per_row = m["flop_per_row"]
            with one_blas_thread():
                peak = max(peak, blas_peak_gflop_per_s())
            if ("this", 1) in digests and ("before", 1) in digests:
                same.append(digests["this", 1] == digests["before", 1])
    med = {b: float(np.median(v)) for b, v in rates.items()}
    out = {
        "config": config, "overrides": overrides, "seed": seed, "repeats": repeats, "blas_threads": 1,
        "baseline_batch": sizes[0], "learn": False,
        "batches": [{"batch": b, "transitions": counts[b], "transitions_per_s": round(med[b], 1),
                     "transitions_per_s_all": [round(v, 1) for v in rates[b]],
                     "ratio_to_baseline": round(med[b] / med[sizes[0]], 3)} for b in sizes],
        "network": network_ceiling(flop_per_row, rows, transitions, peak, med[sizes[0]], "transition"),
    }
    if against:
        before_rate = float(np.median(before_rates))
        # Each round's sizes ran beside that round's REF: their ratio is free of the machine's drift between rounds
        # (its speed changed by a fifth within a minute here), which the ratio of the medians is not.
        paired = {str(b): [round(v / ref, 3) for v, ref in zip(rates[b], before_rates, strict=True)] for b in sizes}
        out["against"] = {"ref": against, "commit": commit, "batch": 1, "transitions_per_s": round(before_rate, 1),
                          "transitions_per_s_all": [round(v, 1) for v in before_rates],
                          "identical_at_batch_1": all(same) if same else None,
                          "ratio_per_batch": {str(b): round(med[b] / before_rate, 3) for b in sizes},
                          "ratio_per_batch_rounds": paired,
                          "ratio_per_batch_paired_median": {b: float(np.median(v)) for b, v in paired.items()}}
        ceiling = out["network"]["transitions_per_s_ceiling"]
        out["against"]["ratio_ceiling"] = None if ceiling is None else round(ceiling / before_rate, 2)
    return out


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (
    CONFIG, GRID, DRONES, TICKS,
    flag("--batch", metavar="B,B,...",
         help="transitions per second of train's collection of B episodes at once (default 1,4,16)"),
    flag("--repeats", type=int, default=1, help="rounds of each batch size"),
    flag("--against", metavar="REF", help="also time that commit's one-episode collection (default: none)"),
)


def command(args) -> dict:
    """`emberswarm bench collect`: train's collection of B episodes at once, against B = 1 (and a commit's)."""
    overrides = {"world": {"grid": args.grid, "ticks": args.ticks}, "drones": {"count": args.drones}}
    return run_collect_bench(args.config, overrides, batch_sizes(args.batch or "1,4,16"), repeats=args.repeats,
                             against=args.against)
