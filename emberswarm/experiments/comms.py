"""`emberswarm experiment comms`: what happens when the shared pheromone map is not perfect.

Every (algorithm, map mode, loss, latency) cell runs the same episodes (episode k uses
episode_seed(seed, k) in every cell: common random numbers), in-process, with the link model of
comms.link.  ``--loss`` and ``--latency`` set ``link.loss`` / ``link.latency`` (every direction);
other link keys come from the scenario or ``--link``.  ``local`` sends no map messages, so it runs once
per algorithm and stands for every loss and latency.  Writes DIR/summary.json and the figures.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agent.factory import make_policy
from comms.link import DIRECTIONS, merge_stats
from core.config import Config, ConfigError
from core.counter_rng import episode_seed
from world.episode import run_batch

from ..atomic import write_json
from ..flags import csv_list, flag, sweep_of
from ..stats import paired_difference
from ..sweep import Sweep

MODES = ("shared", "gossip", "local")
LABELS = {"heuristic": "Heuristic", "levy": "Lévy", "rl": "RL", "hg": "HG-MADQN"}
MODE_STYLE = {"shared": ("tab:blue", "o", "-"), "gossip": ("tab:green", "s", "--"), "local": ("tab:red", "^", ":")}


@dataclass(frozen=True)
class Cell:
    algo: str
    mode: str
    loss: float
    latency: int


def _run(args: tuple[Config, str | None, int, Cell, tuple[int, ...]]) -> list[tuple[Cell, int, dict, float]]:
    """Episodes ``ks`` of one cell, flown as one batch (world.episode.run_batch); each is charged an equal
    share of the batch's time."""
    cfg, policy_path, base_seed, cell, ks = args
    cfg = cfg.replace(link={"mode": cell.mode, "loss": cell.loss, "latency": cell.latency})
    policy = make_policy(cell.algo, cfg, policy_path=policy_path)
    t0 = time.perf_counter()
    episodes = run_batch(cfg, policy, [episode_seed(base_seed, k) for k in ks])
    share = (time.perf_counter() - t0) / len(ks)
    return [(cell, k, ep.record, share) for k, ep in zip(ks, episodes, strict=True)]


def plan(algos: list[str], modes: list[str], losses: list[float], latencies: list[int]) -> list[Cell]:
    cells = []
    for algo in algos:
        for mode in modes:
            if mode == "local":
                cells.append(Cell(algo, mode, 0.0, 0))
            else:
                cells += [Cell(algo, mode, loss, lat) for lat in latencies for loss in losses]
    return cells


def check_args(algos: list[str], modes: list[str], losses: list[float], latencies: list[int]) -> None:
    for a in algos:
        if a not in LABELS:
            raise ConfigError(f"--algos: {a!r} is not one of {sorted(LABELS)}")
    for m in modes:
        if m not in MODES:
            raise ConfigError(f"--modes: {m!r} is not one of {list(MODES)}")
    for v in losses:
        if not 0 <= v <= 1:
            raise ConfigError(f"--loss: {v} is out of range; allowed [0, 1]")
    for v in latencies:
        if v < 0:
            raise ConfigError(f"--latency: {v} must be >= 0 ticks")


def run_comms(cfg: Config, out: str | Path, *, algos: list[str], modes: list[str], losses: list[float],
              latencies: list[int], episodes: int, base_seed: int, policy_path: str | None = None,
              sweep: Sweep | None = None, progress: bool = True, command: list[str] | None = None) -> dict:
    check_args(algos, modes, losses, latencies)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cells = plan(algos, modes, losses, latencies)
    # The slow cells (own maps for every drone) first, so the pool does not end on one long job.
    order = sorted(((c, k) for c in cells for k in range(episodes)),
                   key=lambda ck: (ck[0].mode == "shared" and ck[0].loss == 0 and ck[0].latency == 0, ck[1]))
    sweep = sweep or Sweep()
    tasks = [(cfg, policy_path, base_seed, b[0][0], tuple(k for _, k in b))
             for b in sweep.batches(order, lambda ck: ck[0])]
    results: dict[Cell, dict[int, dict]] = {c: {} for c in cells}
    seconds: dict[Cell, float] = {c: 0.0 for c in cells}
    bar = tqdm(total=len(order), desc="experiment comms", unit="episode", file=sys.stderr, disable=not progress)
    t0 = time.perf_counter()

    def take(cell: Cell, k: int, record: dict, dt: float) -> None:
        results[cell][k] = record
        seconds[cell] += dt
        bar.set_postfix_str(f"{cell.algo} {cell.mode} loss={cell.loss:g} lat={cell.latency}", refresh=False)
        bar.update(1)

    for done in sweep.map(_run, tasks):
        for result in done:
            take(*result)
    bar.close()
    summary = {
        "command": command, "config": cfg.to_dict(), "seed": base_seed, "episodes": episodes,
        "algos": algos, "modes": modes, "loss": losses, "latency": latencies,
        "policy": str(policy_path or "default"),
        "cells": [_cell_summary(c, [results[c][k] for k in range(episodes)], seconds[c], cfg) for c in cells],
        "timing": {"wall_s": time.perf_counter() - t0, "workers": sweep.processes, "executor": sweep.executor},
    }
    write_json(out / "summary.json", summary)
    report(summary, out)
    return summary


def report(summary: dict, out: str | Path) -> None:
    """The figures and DIR/tables.md of a study (also from a summary.json alone: ``--replot``)."""
    out = Path(out)
    plot(summary, out)
    (out / "tables.md").write_text(tables(summary))


def tables(summary: dict) -> str:
    """Markdown tables: burned cells (mean ± s.e.m.), success and traffic per algorithm, mode, loss, latency."""
    n = summary["episodes"]
    lines = [f"Burned cells: mean ± s.e.m. over {n} episodes (the same seeds in every cell); success = "
             "share of missions with < 5 % of the map burned; traffic = map messages and bytes per drone and "
             "tick, all directions.", ""]
    for algo in summary["algos"]:
        lines += [f"### {LABELS.get(algo, algo)}", "",
                  "| mode | latency | " + " | ".join(f"loss {v:g}" for v in summary["loss"]) + " |",
                  "|---|---|" + "---|" * len(summary["loss"])]
        for mode in summary["modes"]:
            for lat in (summary["latency"] if mode != "local" else [None]):
                row = []
                for loss in summary["loss"]:
                    pts = _series(summary, algo, mode, "loss", {"latency": lat} if lat is not None else {})
                    c = next((p for p in pts if p["loss"] == loss), None)
                    row.append("" if c is None else f"{c['burned_mean']:.0f} ± {c['burned_sem']:.0f} "
                               f"({100 * c['success_rate']:.0f} %)")
                lines.append(f"| {mode} | {'any' if lat is None else lat} | " + " | ".join(row) + " |")
        lines += ["", "| mode | messages / drone / tick | bytes / drone / tick | delivered (loss 0 → max) |",
                  "|---|---|---|---|"]
        for mode in summary["modes"]:
            cells = [c for c in summary["cells"] if c["algo"] == algo and c["mode"] == mode]
            base = min(cells, key=lambda c: (c["loss"], c["latency"]))
            worst = max(cells, key=lambda c: (c["loss"], -c["latency"]))
            fr = [sum(c["link"][d]["delivered"] for d in DIRECTIONS) / max(sum(c["link"][d]["sent"]
                  for d in DIRECTIONS), 1) for c in (base, worst)]
            lines.append(f"| {mode} | {base['messages_per_drone_tick']:.2f} | {base['bytes_per_drone_tick']:.0f} | "
                         + (f"{100 * fr[0]:.0f} % → {100 * fr[1]:.0f} % |" if mode != "local" else "– |"))
        lines.append("")
    lines += _paired_tables(summary)
    return "\n".join(lines)


def _burned(cell: dict) -> list[float]:
    return [e["burned_total"] for e in sorted(cell["episodes"], key=lambda e: e["seed"])]


def _paired_tables(summary: dict) -> list[str]:
    """Each cell against the perfect shared map of its algorithm, and HG - heuristic in the same cell; both
    paired over the seeds every cell flies."""
    def find(algo, mode, loss, lat):
        return next((c for c in summary["cells"] if c["algo"] == algo and c["mode"] == mode
                     and c["loss"] == loss and c["latency"] == lat), None)

    lines = ["### Paired against the perfect shared map", "",
             "Mean per-seed difference of burned cells (and in % of the reference mean), 95 % t interval.", "",
             "| algorithm | mode | loss | latency | difference | % | 95 % CI |", "|---|---|---|---|---|---|---|"]
    for algo in summary["algos"]:
        ref = find(algo, "shared", 0.0, 0) or find(algo, "shared", 0, 0)
        if ref is None:
            continue
        for c in summary["cells"]:
            if c["algo"] != algo or c is ref or (c["mode"] == "gossip" and c["loss"] == 0 and c["latency"] == 0):
                continue
            d = paired_difference(_burned(c), _burned(ref))
            lines.append(f"| {LABELS.get(algo, algo)} | {c['mode']} | {c['loss']:g} | "
                         f"{'any' if c['mode'] == 'local' else c['latency']} | {d['mean']:+.0f} | "
                         f"{100 * d['mean'] / ref['burned_mean']:+.1f} % | "
                         f"[{d['ci95'][0]:+.0f}, {d['ci95'][1]:+.0f}] |")
    if {"hg", "heuristic"} <= set(summary["algos"]):
        lines += ["", "### HG-MADQN - heuristic, same cell", "",
                  "| mode | loss | latency | difference | 95 % CI |", "|---|---|---|---|---|"]
        for c in summary["cells"]:
            if c["algo"] != "hg":
                continue
            h = find("heuristic", c["mode"], c["loss"], c["latency"])
            if h is not None:
                d = paired_difference(_burned(c), _burned(h))
                lines.append(f"| {c['mode']} | {c['loss']:g} | {'any' if c['mode'] == 'local' else c['latency']} | "
                             f"{d['mean']:+.0f} | [{d['ci95'][0]:+.0f}, {d['ci95'][1]:+.0f}] |")
    return lines + [""]


def _cell_summary(cell: Cell, records: list[dict], seconds: float, cfg: Config) -> dict:
    burned = np.array([r["burned_total"] for r in records], dtype=np.float64)
    link = merge_stats([r["link"] for r in records])
    per = cfg.world.ticks * max(cfg.drones.count, 1) * len(records)
    return {
        **asdict(cell), "independent_of_link": cell.mode == "local",
        "burned_mean": float(burned.mean()), "burned_std": float(burned.std(ddof=1)) if burned.size > 1 else 0.0,
        "burned_sem": float(burned.std(ddof=1) / np.sqrt(burned.size)) if burned.size > 1 else 0.0,
        "success_rate": float(np.mean([r["success"] for r in records])),
        "seen_final_mean": float(np.mean([r["seen_fraction"][-1] for r in records])),
        "messages_per_drone_tick": sum(link[d]["sent"] for d in DIRECTIONS) / per,
        "bytes_per_drone_tick": sum(link[d]["bytes"] for d in DIRECTIONS) / per,
        "link": link,
        "episodes": [{"seed": r["seed"], "burned_total": r["burned_total"], "success": r["success"]}
                     for r in records],
        "seconds_per_episode": seconds / max(len(records), 1),
    }


# ------------------------------------------------------------------------------------------- figures


def _series(summary: dict, algo: str, mode: str, x: str, fixed: dict) -> list[dict]:
    """The cells of one line of a figure, sorted by ``x``; local (link-independent) spans every x."""
    cells = [c for c in summary["cells"] if c["algo"] == algo and c["mode"] == mode]
    if mode == "local" and cells:
        return [{**cells[0], x: v} for v in summary[x]]
    cells = [c for c in cells if all(c[k] == v for k, v in fixed.items())]
    return sorted(cells, key=lambda c: c[x])


def plot(summary: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    algos, modes = summary["algos"], summary["modes"]
    lat0 = min(summary["latency"])
    loss0 = min(summary["loss"])
    n = summary["episodes"]

    def panel(fname: str, x: str, y: str, fixed: dict, xlabel: str, ylabel: str, title: str) -> None:
        fig, axes = plt.subplots(1, len(algos), figsize=(5.2 * len(algos), 4), sharey=True, squeeze=False)
        for ax, algo in zip(axes[0], algos, strict=True):
            for mode in modes:
                pts = _series(summary, algo, mode, x, fixed)
                if not pts:
                    continue
                color, marker, ls = MODE_STYLE[mode]
                xs, ys = [p[x] for p in pts], [p[y] for p in pts]
                err = [p["burned_sem"] for p in pts] if y == "burned_mean" else None
                ax.errorbar(xs, ys, yerr=err, color=color, marker=marker, ls=ls, capsize=3, label=mode)
            ax.set_title(LABELS.get(algo, algo))
            ax.set_xlabel(xlabel)
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel(ylabel)
        axes[0][-1].legend(title="map mode")
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=120)
        plt.close(fig)

    panel("burned_vs_loss.png", "loss", "burned_mean", {"latency": lat0}, "message loss probability",
          "burned cells (mean ± s.e.m.)", f"Burned cells vs loss (latency {lat0}, {n} episodes per point)")
    panel("success_vs_loss.png", "loss", "success_rate", {"latency": lat0}, "message loss probability",
          "success rate", f"Success (< 5 % burned) vs loss (latency {lat0}, {n} episodes per point)")
    panel("burned_vs_latency.png", "latency", "burned_mean", {"loss": loss0}, "latency (ticks)",
          "burned cells (mean ± s.e.m.)", f"Burned cells vs latency (loss {loss0:g})")

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    width = 0.8 / max(len(algos), 1)
    for j, algo in enumerate(algos):
        for metric, ax in zip(("messages_per_drone_tick", "bytes_per_drone_tick"), axes, strict=True):
            vals = []
            for mode in modes:
                pts = [c for c in summary["cells"] if c["algo"] == algo and c["mode"] == mode
                       and c["loss"] == loss0 and c["latency"] == lat0]
                vals.append(pts[0][metric] if pts else 0.0)
            ax.bar(np.arange(len(modes)) + j * width, vals, width, label=LABELS.get(algo, algo))
    for ax, label in zip(axes, ("map messages per drone per tick", "map bytes per drone per tick"), strict=True):
        ax.set_xticks(np.arange(len(modes)) + width * (len(algos) - 1) / 2, modes)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    axes[1].legend()
    fig.suptitle(f"Traffic of each map mode (loss {loss0:g}, latency {lat0}; all directions)")
    fig.tight_layout()
    fig.savefig(out / "traffic.png", dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (
    flag("--episodes", type=int, help="episodes per cell (default 10)"),
    flag("--algos", default="heuristic,hg", help="algorithms (heuristic, levy, rl, hg)"),
    flag("--modes", default="shared,gossip,local", help="map modes"),
    flag("--loss", default="0,0.2,0.5,0.8", help="loss probabilities (link.loss)"),
    flag("--latency", default="0,10", help="latencies in ticks (link.latency)"),
    flag("--replot", action="store_true", help="redraw figures and tables from DIR/summary.json"),
    flag("--policy", help="policy.safetensors for rl and hg (default: the shipped models)"),
)


def command(cfg: Config, args) -> dict:
    """`emberswarm experiment comms`: the link study (or --replot), and the line it prints."""
    if args.replot:
        report(json.loads((Path(args.out) / "summary.json").read_text()), args.out)
        return {"out": str(args.out), "replotted": True}
    summary = run_comms(
        cfg, args.out, algos=csv_list(args.algos, str, "--algos"), modes=csv_list(args.modes, str, "--modes"),
        losses=csv_list(args.loss, float, "--loss"), latencies=csv_list(args.latency, int, "--latency"),
        episodes=args.episodes or 10, base_seed=cfg.world.seed, policy_path=args.policy, sweep=sweep_of(args),
        progress=not args.quiet, command=args.command_line)
    return {"out": str(args.out), "cells": len(summary["cells"]), "wall_s": round(summary["timing"]["wall_s"], 1)}
