"""`emberswarm experiment sensing`: calibrate the seen footprint on Fig. 7, and nothing else.

The paper's coverage ("seen" ~ 18 % at t = 51, 78 % at t = 151, 96 % at t = 351, Fig. 7) is out of reach
with a 5x5 seen footprint: 78 % of 300x300 cells by t = 151 needs 9.3 newly seen cells per drone and tick,
and a 5x5 footprint reveals at most 5 straight ahead and 9 diagonally.  We read the sensing as one
footprint of radius r used everywhere Eq. 2 and the reward look at "seen": the cells marked seen
(drones.seen_radius), the window in which N_new / N_old are counted around a candidate cell
(heuristic.count_radius: what the move would reveal, so N_new keeps its information) and the R_new window
(reward.window_radius).  r is the one free parameter; it is chosen on Fig. 7 alone (the three coverage
points, no burned-cell metric), with the heuristic (HG-MADQN's lambda = 0 half, which needs no training),
on calibration seeds that neither training nor the evaluation protocol use.  Both readings of the border
of Eq. 4 are measured beside it.

Radii above the detection radius are measured but not chosen: a cell "seen" from farther away than fire
can be detected would count as explored while a fire in it stays unseen, and Eq. 2 would steer drones
away from it.  ``reach_bound`` is the ceiling no policy can pass: after t one-cell moves from the base, a
drone is within Chebyshev distance t of its start, so every seen cell lies in the square of side
base + base_radius + t + r + 1 at the base's corner.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agent.heuristic import HeuristicPolicy
from core.config import Config
from core.counter_rng import episode_seed
from world.episode import run_batch

from ..flags import flag, sweep_of
from ..sweep import Sweep

FIG7 = {51: 0.18, 151: 0.78, 351: 0.96}  # the paper's coverage points (tick: seen fraction)
RADII = (2, 3, 4, 5, 6, 7)
BOUNDARIES = ("absorbing", "reflecting")
CALIBRATION_SEED = 7_000_001  # base seed of the calibration episodes: not 0 (the paper protocol), not training


def sensing_reading(cfg: Config, radius: int, boundary: str | None = None) -> Config:
    """``cfg`` with one footprint of ``radius`` for seen cells, N_new / N_old and R_new."""
    pher = {} if boundary is None else {"boundary": boundary}
    return cfg.replace(drones={"seen_radius": radius}, heuristic={"count_radius": radius},
                       reward={"window_radius": radius}, pheromone=pher)


def reach_bound(cfg: Config, radius: int, t: int) -> float:
    """The largest seen fraction any policy can reach after ``t`` ticks of one-cell moves."""
    n, d = cfg.world.grid, cfg.drones
    reach = int(np.floor(d.base_radius)) + t + radius + 1
    side_x, side_y = min(n, d.base_x + reach), min(n, d.base_y + reach)
    return side_x * side_y / n**2


def coverage_at(seen_fraction: list[float], ticks=tuple(FIG7)) -> dict[str, float]:
    """Seen fraction after t ticks (``seen_fraction[t - 1]``), for each t of Fig. 7."""
    return {str(t): float(seen_fraction[min(t, len(seen_fraction)) - 1]) for t in ticks}


def _episodes(batch: tuple[tuple[Config, int, str, int], ...]) -> list[tuple[int, str, list[float]]]:
    """The heuristic's episodes of one reading, one per seed, flown as one batch (world.episode.run_batch)."""
    cfg, radius, boundary, _ = batch[0]
    c = sensing_reading(cfg, radius, boundary)
    episodes = run_batch(c, HeuristicPolicy(c), [a[-1] for a in batch])
    return [(radius, boundary, ep.record["seen_fraction"]) for ep in episodes]


def run_sensing(cfg: Config, out: str | Path, episodes: int = 4, base_seed: int = CALIBRATION_SEED,
                sweep: Sweep | None = None, progress: bool = True, command: list[str] | None = None) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = cfg.replace(world={"ticks": max(cfg.world.ticks, max(FIG7))})
    jobs = [(cfg, r, b, episode_seed(base_seed, k)) for r in RADII for b in BOUNDARIES for k in range(episodes)]
    curves: dict[tuple[int, str], list[list[float]]] = {}
    bar = tqdm(total=len(jobs), desc="experiment sensing", unit="episode", file=sys.stderr, disable=not progress)
    for radius, boundary, seen in (sweep or Sweep()).map_batches(_episodes, jobs):
        curves.setdefault((radius, boundary), []).append(seen)
        bar.update(1)
    bar.close()
    readings = []
    for (radius, boundary), runs in sorted(curves.items()):
        mean = np.mean(np.array(runs), axis=0)
        cov = coverage_at(mean.tolist())
        err = {t: cov[str(t)] - FIG7[t] for t in FIG7}
        readings.append({"seen_radius": radius, "boundary": boundary, "coverage": cov,
                         "error": {str(t): round(e, 4) for t, e in err.items()},
                         "max_abs_error": round(max(abs(e) for e in err.values()), 4),
                         "reach_bound": {str(t): round(reach_bound(cfg, radius, t), 4) for t in FIG7},
                         "seen_fraction_mean": [round(v, 5) for v in mean.tolist()]})
    allowed = [r for r in readings if r["seen_radius"] <= cfg.drones.detect_radius]
    best = min(allowed, key=lambda r: (r["max_abs_error"], r["seen_radius"]))
    summary = {"command": command, "observable": "Fig. 7 seen fraction at t = 51, 151, 351 (HG-MADQN, paper)",
               "paper": {str(t): v for t, v in FIG7.items()}, "policy": "heuristic", "episodes": episodes,
               "seeds": [episode_seed(base_seed, k) for k in range(episodes)],
               "criterion": "smallest max |ours - paper| over the three points, among seen_radius <= "
                            "drones.detect_radius (a seen cell must have been checked for fire)", "chosen": {
                   "seen_radius": best["seen_radius"], "boundary": best["boundary"]},
               "readings": readings, "config": cfg.to_dict()}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    plot(summary, out / "sensing_calibration.png")
    return summary


def plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, boundary in zip(axes, BOUNDARIES, strict=True):
        for r in summary["readings"]:
            if r["boundary"] == boundary:
                mean = r["seen_fraction_mean"]
                ax.plot(np.arange(1, len(mean) + 1), mean, label=f"footprint {2 * r['seen_radius'] + 1}²")
        ax.scatter([int(t) for t in summary["paper"]], list(summary["paper"].values()), c="k", zorder=5,
                   label="paper, Fig. 7")
        ax.set_title(f"border: {boundary}")
        ax.set_xlabel("tick")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("seen fraction (heuristic, mean)")
    axes[1].legend(fontsize=8)
    fig.suptitle("Sensing footprint against Fig. 7 (calibration seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (flag("--episodes", type=int, help="episodes per radius (default 4)"),)


def command(cfg: Config, args) -> dict:
    """`emberswarm experiment sensing`: the seen footprint calibrated on Fig. 7, and the line it prints."""
    summary = run_sensing(cfg, args.out, episodes=args.episodes or 4,
                          base_seed=CALIBRATION_SEED if args.seed is None else cfg.world.seed,
                          sweep=sweep_of(args), progress=not args.quiet, command=args.command_line)
    return {"out": str(args.out), "chosen": summary["chosen"]}
