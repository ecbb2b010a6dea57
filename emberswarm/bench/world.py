"""`emberswarm bench world`: the world step against a memory-bandwidth floor measured in the same run,
and (``--lattice-forest PATH``) against rhaksar/simulators' LatticeForest advanced in alternation."""

from __future__ import annotations

import importlib
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import numpy as np

from agent.heuristic import HeuristicPolicy
from core.config import POLICIES, Config
from world.engine import warm_kernels
from world.fire import BURNING
from world.sensing import observe
from world.state import init_state
from world.step import step

from ..flags import CONFIG, DRONES, GRID, TICKS, flag
from . import batch_sizes, bench_config

BURNING_BINS = (0, 50, 150, 300, 500)  # lower edges of the burning-cell bins; the last is open


def _median_ms(samples: list[float]) -> float:
    return float(np.median(samples) * 1e3)


def by_burning(step_s: list[float], burning: list[int], edges: tuple[int, ...] = BURNING_BINS) -> list[dict]:
    """The step's median and p90 per bin of burning cells at the start of the tick (bins with ticks only)."""
    t, b = np.asarray(step_s) * 1e3, np.asarray(burning)
    out = []
    for lo, hi in zip(edges, (*edges[1:], None), strict=True):
        sel = (b >= lo) & (b < hi) if hi is not None else b >= lo
        if sel.any():
            out.append({"burning_lo": lo, "burning_hi": hi, "ticks": int(sel.sum()),
                        "ms_median": round(float(np.median(t[sel])), 4),
                        "ms_p90": round(float(np.percentile(t[sel], 90)), 4)})
    return out


def _recorded_actions(cfg: Config, seed: int) -> tuple[list, float]:
    """A heuristic episode's actions (so that the timed steps replay realistic moves) and its ticks/s."""
    policy = HeuristicPolicy(cfg)
    state = init_state(cfg, seed)
    recorded = []
    start = time.perf_counter()
    for _ in range(cfg.world.ticks):
        actions = policy.act(observe(state), seed)
        recorded.append(actions)
        state, _ = step(state, actions, seed, inplace=True)
    return recorded, cfg.world.ticks / (time.perf_counter() - start)


def run_bench(cfg: Config, seed: int = 0) -> dict:
    """Median step time (drones, sensing, rewards, observations; no policy), heuristic ticks/s end to
    end, and the time to copy every state array once."""
    ticks = cfg.world.ticks
    warm_kernels()  # the compiled kernels load before the clock starts, as they do when a Sim is made
    recorded, sim_ticks_per_s = _recorded_actions(cfg, seed)
    state = init_state(cfg, seed)
    step_s, copy_s, burning = [], [], []
    for actions in recorded:
        burning.append(int(np.count_nonzero(state.cells == BURNING)))
        t0 = time.perf_counter()
        state, _ = step(state, actions, seed, inplace=True)
        observe(state)
        t1 = time.perf_counter()
        state.copy()
        t2 = time.perf_counter()
        step_s.append(t1 - t0)
        copy_s.append(t2 - t1)
    step_ms, copy_ms = _median_ms(step_s), _median_ms(copy_s)
    return {
        "grid": cfg.world.grid, "drones": cfg.drones.count, "ticks": ticks,
        "ms_per_tick_median": round(step_ms, 4),
        "ms_per_tick_p90": round(float(np.percentile(step_s, 90) * 1e3), 4),
        "sim_ticks_per_s": round(sim_ticks_per_s, 1),
        "copy_ms": round(copy_ms, 4),
        "ratio_to_copy": round(step_ms / copy_ms, 2) if copy_ms > 0 else None,
        "by_burning": by_burning(step_s, burning),
    }


# --- against LatticeForest --------------------------------------------------------------------------

COMPARE_BINS = (50, 150, 300, 500)  # the burning-cell bins of the comparison: [50, 150), [150, 300), [300, 500)
TARGET_RATIO = 10.0


class FireSimulator(Protocol):
    """What the comparison needs of the reference: LatticeForest's ``update``, ``reset`` and ``fires``."""

    fires: list

    def update(self) -> None: ...

    def reset(self) -> None: ...


def lattice_forest_factory(path: str | Path) -> Callable[[int, int], FireSimulator]:
    """(grid, seed) -> a LatticeForest of a checkout of github.com/rhaksar/simulators at ``path``
    (the folder that holds its ``simulators`` package).  It starts from its own default fire, the 4x4
    square at the centre, handed in as ``initial_fire`` because its own placement adds -1 to a uint8,
    which numpy 2 refuses."""
    root = Path(path).expanduser().resolve()
    if not (root / "simulators" / "fires" / "LatticeForest.py").is_file():
        raise SystemExit(f"emberswarm bench: --lattice-forest {str(path)!r} holds no "
                         "simulators/fires/LatticeForest.py (a checkout of github.com/rhaksar/simulators)")
    sys.path.insert(0, str(root))
    try:
        lattice_forest = importlib.import_module("simulators.fires.LatticeForest").LatticeForest
    finally:
        sys.path.remove(str(root))

    def make(grid: int, seed: int) -> FireSimulator:
        c = (grid - 1) // 2
        square = [(c + dr, c + dc) for dr in range(-1, 3) for dc in range(-1, 3)]
        return lattice_forest(grid, rng=seed, initial_fire=square)

    return make


def _git_commit(path: str | Path) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(path), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None


def compare_reference(cfg: Config, make_reference: Callable[[int, int], FireSimulator], seed: int = 0,
                      repeats: int = 1, blocks: tuple[int, ...] = (1, 50),
                      edges: tuple[int, ...] = COMPARE_BINS) -> dict:
    """Our step (fire, both fields, drones, observations: what ``run_bench`` times) against a reference
    fire simulator's ``update``, in one process, the two advanced in alternation so that both see the
    same state of the machine: ``block`` ticks of one, then ``block`` of the other.  Block 1 alternates
    every tick, which also runs each with its caches cold from the other (it costs our step about
    0.4 ms here); longer blocks let each run warm, as it would alone.  Each simulator is binned by its
    own burning cells at the start of its tick; the reference is reset (untimed) when it burns out or
    passes the last bin, so that it keeps sampling the bins.  Repeat r uses seed + r for both."""
    recorded = [_recorded_actions(cfg, seed + r)[0] for r in range(repeats)]
    out = []
    for block in blocks:
        runs = [_alternate(cfg, recorded[r], make_reference(cfg.world.grid, seed + r), seed + r, block, edges)
                for r in range(repeats)]
        ratios = [b["ratio"] for run in runs for b in run]
        worst = min((x for x in ratios if x is not None), default=None)
        out.append({"block": block, "repeats": runs, "min_ratio": worst,
                    "target_met": worst is not None and None not in ratios and worst >= TARGET_RATIO})
    return {"grid": cfg.world.grid, "drones": cfg.drones.count, "ticks": cfg.world.ticks, "seed": seed,
            "target_ratio": TARGET_RATIO, "blocks": out}


def _alternate(cfg: Config, recorded: list, ref: FireSimulator, seed: int, block: int,
               edges: tuple[int, ...]) -> list[dict]:
    state = init_state(cfg, seed)
    ours_s, ours_b, ref_s, ref_b = [], [], [], []
    for start in range(0, len(recorded), block):
        for _ in range(block):
            ref_b.append(len(ref.fires))
            t0 = time.perf_counter()
            ref.update()
            ref_s.append(time.perf_counter() - t0)
            if not ref.fires or len(ref.fires) >= edges[-1]:
                ref.reset()
        for actions in recorded[start:start + block]:
            ours_b.append(int(np.count_nonzero(state.cells == BURNING)))
            t0 = time.perf_counter()
            state, _ = step(state, actions, seed, inplace=True)
            observe(state)
            ours_s.append(time.perf_counter() - t0)
    return _compare_bins(ours_s, ours_b, ref_s, ref_b, edges)


def _compare_bins(ours_s: list[float], ours_b: list[int], ref_s: list[float], ref_b: list[int],
                  edges: tuple[int, ...]) -> list[dict]:
    all_edges = (0, *edges)  # ticks below the first bin and past the last fall into bins left out here
    ours = {(b["burning_lo"], b["burning_hi"]): b for b in by_burning(ours_s, ours_b, all_edges)}
    ref = {(b["burning_lo"], b["burning_hi"]): b for b in by_burning(ref_s, ref_b, all_edges)}
    out = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        o, f = ours.get((lo, hi)), ref.get((lo, hi))
        out.append({"burning_lo": lo, "burning_hi": hi,
                    "ticks": o["ticks"] if o else 0, "ms_median": o["ms_median"] if o else None,
                    "ms_p90": o["ms_p90"] if o else None,
                    "ref_ticks": f["ticks"] if f else 0, "ref_ms_median": f["ms_median"] if f else None,
                    "ratio": round(f["ms_median"] / o["ms_median"], 2) if o and f else None})
    return out


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (
    CONFIG, GRID, DRONES, TICKS,
    flag("--lattice-forest", metavar="PATH",
         help="also time rhaksar/simulators' LatticeForest (a checkout at PATH) in alternation with the step, per "
              "burning-cell bin (--repeats episodes)"),
    flag("--batch", metavar="B,B,...",
         help="world-ticks per second of batches of B episodes (e.g. 1,4,16,64; the first is the baseline), "
              "interleaved over --repeats rounds, with memory per world"),
    flag("--policy", help="--batch: policy.safetensors for --algo rl/hg (default: the shipped model)"),
    flag("--algo", choices=POLICIES, help="--batch: policy (default hg)"),
    flag("--repeats", type=int, default=1, help="--lattice-forest: episodes of the comparison; --batch: rounds"),
)


def command(args) -> dict:
    """`emberswarm bench world`: the step against its reference; with --batch, batches of worlds."""
    cfg = bench_config(args)
    if args.batch:
        from .batch import run_batch_bench

        return run_batch_bench(cfg, batch_sizes(args.batch), algo=args.algo or "hg", repeats=args.repeats,
                               policy_path=args.policy)
    result = run_bench(cfg)
    if args.lattice_forest:
        result["lattice_forest"] = {
            "reference": "github.com/rhaksar/simulators LatticeForest", "path": str(args.lattice_forest),
            "commit": _git_commit(args.lattice_forest),
            **compare_reference(cfg, lattice_forest_factory(args.lattice_forest), repeats=args.repeats)}
    return result
