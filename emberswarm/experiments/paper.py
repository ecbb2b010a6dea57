"""`emberswarm experiment paper`: the paper's evaluation protocol, reproduced on our simulator.

Heuristic, Levy, RL and HG-MADQN on the same seeds (common random numbers: episode k of every arm uses
episode_seed(seed, k)), the lambda study and the swarm-size study, figures in the paper's style and
Table 2 (std of burned cells per interval) beside the paper's numbers.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agent.factory import make_policy
from agent.learned import hg_policy, load_qnet
from core.config import POLICIES, Config, ConfigError
from core.counter_rng import episode_seed
from core.seeds import SEED_SETS, seed_set
from world.episode import run_batch, run_episode
from world.metrics import summarise

from ..flags import csv_list, flag, sweep_of
from ..recipe import recipe_networks, recipe_paired
from ..simulate import config_for_algo
from ..stats import bootstrap_ci
from ..sweep import Sweep
from .sensing import FIG7, coverage_at

PAPER_TABLE2 = {  # std of burned cells per 100 ticks, paper Table 2
    "heuristic": [24.9, 625.1, 1014.3, 1116.4, 754.1, 621.8],
    "hg": [22.7, 202.8, 360.6, 468.3, 466.8, 457.8],
    "levy": [23.9, 343.3, 642.8, 675.2, 626.5, 511.5],
    "rl": [13.8, 261.9, 665.3, 996.1, 1103.3, 629.5],
}
PAPER_SUCCESS = {"hg": 13, "heuristic": 10, "levy": 3, "rl": 2}  # of 20 missions (Fig. 6)
LABELS = {"heuristic": "Heuristic", "levy": "Lévy", "rl": "RL", "hg": "HG-MADQN", "none": "no drones"}
LAMBDAS = (0.0, 0.25, 0.5, 0.75, 1.0)
SWARM_SIZES = (10, 20, 30, 40, 50)
SNAPSHOT_TICKS = (100, 200, 300)
FIG9_JOB = "fig9"  # the sweep job of Fig. 9's snapshot episode (run_paper)


@dataclass(frozen=True)
class Job:
    arm: str  # key in summary.json
    algo: str
    drones: int
    lam: float | None
    episode: int
    net: int = 0  # which network of the arm's recipe flies it (0 for a single network)
    seed: int | None = None  # the episode's seed; None = episode_seed(base_seed, episode)


def _run_jobs(args: tuple[Config, str | None, str | None, int, tuple[Job, ...]]) -> list[tuple[Job, dict]]:
    """Episodes of one arm and network (Sweep.batches), flown as one batch (world.episode.run_batch)."""
    cfg, policy_path, rl_policy_path, base_seed, jobs = args
    job = jobs[0]
    cfg = config_for_algo(cfg.replace(drones={"count": job.drones}), job.algo)
    if job.arm.startswith("lambda_"):  # the lambda study is Algorithm 1's coin at each lambda, whatever [fusion] says
        cfg = cfg.replace(fusion={"mode": "coin"})
    if job.algo == "hg":
        policy = hg_policy(cfg, load_qnet(policy_path), job.lam)
    else:
        policy = make_policy(job.algo, cfg, policy_path=rl_policy_path if job.algo == "rl" else policy_path)
    seeds = [episode_seed(base_seed, j.episode) if j.seed is None else j.seed for j in jobs]
    return [(j, ep.record) for j, ep in zip(jobs, run_batch(cfg, policy, seeds), strict=True)]


def _sweep_job(args: tuple) -> list[tuple[Job | None, dict]]:
    """One job of the protocol's sweep: a batch of episodes (``_run_jobs``), or Fig. 9's snapshot episode
    (``FIG9_JOB``, first in the sweep, so that a worker flies it beside the protocol's episodes instead of after)."""
    if args[0] == FIG9_JOB:
        return [(None, snapshots(*args[1:]))]
    return _run_jobs(args)


def paired(arms: dict, reference: str = "heuristic") -> dict:
    """Per arm: burned_total(arm) - burned_total(reference) on the same seeds (common random numbers).  An arm
    flown by a recipe's networks is paired network by network, its interval over networks and seeds."""
    ref = np.array(arms[reference]["burned_total"], dtype=np.float64)
    out = {}
    for arm, a in arms.items():
        if arm == reference or arm.startswith("drones_"):
            continue  # a swarm of another size is not a paired comparison with the reference swarm
        if "burned_total_by_network" in a and "burned_total_by_network" not in arms[reference]:
            out[arm] = {"reference": reference, **recipe_paired(a["burned_total_by_network"], ref)}
            continue
        if len(a["burned_total"]) != ref.size:
            continue
        diff = np.array(a["burned_total"], dtype=np.float64) - ref
        out[arm] = {"reference": reference, "mean": float(diff.mean()), "ci95": bootstrap_ci(diff),
                    "n": int(diff.size), "lower_than_reference": int((diff < 0).sum())}
    return out


def success_curve(arms: dict, grid: int, points: int = 61) -> dict:
    """Share of missions with fewer burned cells than each limit, for limits from 0 to 10 % of the map."""
    limits = np.linspace(0, 0.10 * grid * grid, points).round().astype(int)
    return {"limits": limits.tolist(),
            **{arm: [float(np.mean(np.array(a["burned_total"]) < lim)) for lim in limits]
               for arm, a in arms.items() if arm in POLICIES}}


def plan(cfg: Config, episodes: int) -> list[Job]:
    """Every arm of the protocol; lambda 0 / 1 and 50 drones reuse the main arms they equal."""
    n = cfg.drones.count
    jobs = [Job(a, a, n, cfg.train.fusion_lambda if a == "hg" else None, k)
            for a in POLICIES for k in range(episodes)]
    jobs += [Job(f"lambda_{lam}", "hg", n, lam, k) for lam in LAMBDAS
             if lam not in (0.0, 1.0) and arm_of_lambda(cfg, lam) != "hg" for k in range(episodes)]
    jobs += [Job(f"drones_{d}", "hg", d, cfg.train.fusion_lambda, k) for d in SWARM_SIZES if d != n
             for k in range(episodes)]
    return jobs


def arm_of_lambda(cfg: Config, lam: float) -> str:
    """The arm of the lambda study at ``lam``: the hg arm is Algorithm 1 at train.fusion_lambda only when
    [fusion] is the coin; under another mode lambda 0.5 is an arm of its own."""
    hg = {cfg.train.fusion_lambda: "hg"} if cfg.fusion.mode == "coin" else {}
    return {0.0: "heuristic", 1.0: "rl", **hg}.get(lam, f"lambda_{lam}")


def arm_of_size(cfg: Config, d: int) -> str:
    return "hg" if d == cfg.drones.count else f"drones_{d}"


def snapshots(cfg: Config, policy_path: str | None, seed: int) -> dict[int, dict[str, np.ndarray]]:
    """rho_fire, rho_cov and the fire map of one HG-MADQN episode at the Fig. 9 ticks."""
    shots: dict[int, dict[str, np.ndarray]] = {}

    def grab(state, events) -> None:
        if state.tick in SNAPSHOT_TICKS:
            shots[state.tick] = {"rho_fire": state.rho_fire.copy(), "rho_cov": state.rho_cov.copy(),
                                 "cells": state.cells.copy(), "x": state.x.copy(), "y": state.y.copy()}

    run_episode(cfg.replace(world={"ticks": max(SNAPSHOT_TICKS)}), hg_policy(cfg, load_qnet(policy_path)),
                seed, on_tick=grab)
    return shots


def recipe_jobs(jobs: list[Job], hg_nets: int, rl_nets: int, seeds: list[int]) -> list[Job]:
    """Every job once per network of its arm's recipe (the hg arms: ``hg_nets``, rl: ``rl_nets``), on ``seeds``."""
    out = []
    for j in jobs:
        nets = hg_nets if j.algo == "hg" else rl_nets if j.algo == "rl" else 1
        out += [dataclasses.replace(j, net=k, seed=seeds[j.episode]) for k in range(nets)]
    return out


def run_paper(cfg: Config, out: str | Path, episodes: int, base_seed: int, policy_path: str | None = None,
              sweep: Sweep | None = None, progress: bool = True, rl_policy_path: str | None = None,
              command: list[str] | None = None, seed_set_name: str = "paper", only_arms: list[str] | None = None
              ) -> dict:
    """``policy_path`` flies the hg arms (default models/hg-madqn.safetensors), ``rl_policy_path`` the rl
    arm (default models/madqn.safetensors, the separately trained pure MADQN).  Either may name a recipe's
    folder of networks (emberswarm.recipe): its arms are then flown by every network, pooled, and paired
    against the heuristic with an interval over networks and seeds.  ``seed_set_name`` picks the episode seeds
    (core.seeds): ``paper`` (episode_seed(base_seed, k)), ``validation`` or ``test``.  ``only_arms`` flies those
    arms of the plan alone (plus the heuristic and Lévy, the references of the paired tables)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    hg_nets = [str(p) for p in recipe_networks(policy_path)] if policy_path else [None]
    rl_nets = [str(p) for p in recipe_networks(rl_policy_path)] if rl_policy_path else [None]
    seeds = seed_set(seed_set_name, episodes, base_seed)
    planned = plan(cfg, episodes)
    if only_arms is not None:
        unknown = sorted(set(only_arms) - {j.arm for j in planned})
        if unknown:
            raise ConfigError(f"--arms {','.join(unknown)}: no such arm; the plan has "
                             f"{sorted({j.arm for j in planned})}")
        planned = [j for j in planned if j.arm in {*only_arms, "heuristic", "levy"}]
    jobs = recipe_jobs(planned, len(hg_nets), len(rl_nets), seeds)
    records: dict[str, list[tuple[int, int, dict]]] = {}
    bar = tqdm(total=len(jobs), desc="experiment paper", unit="episode", file=sys.stderr, disable=not progress)
    sweep = sweep or Sweep()
    args: list[tuple] = [(cfg, hg_nets[b[0].net if b[0].algo == "hg" else 0],
                          rl_nets[b[0].net if b[0].algo == "rl" else 0], base_seed, tuple(b))
                         for b in sweep.batches(jobs, lambda j: (j.arm, j.net))]
    if any(j.arm == "hg" for j in jobs):
        args.insert(0, (FIG9_JOB, cfg, hg_nets[0], seeds[0]))
    shots: dict = {}
    for done in sweep.map(_sweep_job, args):
        for job, rec in done:
            if job is None:
                shots = rec
                continue
            records.setdefault(job.arm, []).append((job.net, job.episode, rec))
            bar.update(1)
    bar.close()
    arms = {arm: [r for _, _, r in sorted(recs, key=lambda t: t[:2])] for arm, recs in records.items()}
    networks = {arm: max(n for n, _, _ in recs) + 1 for arm, recs in records.items()}
    arm_data = {arm: {"summary": summarise(recs), "burned_total": [r["burned_total"] for r in recs],
                      "success": [r["success"] for r in recs], "seeds": [r["seed"] for r in recs],
                      "burned_per_interval": [r["burned_per_interval"] for r in recs],
                      "payload_per_interval": [r["payload_per_interval"] for r in recs],
                      "seen_fraction_mean": [round(v, 5) for v in
                                             np.mean([r["seen_fraction"] for r in recs], axis=0).tolist()]}
                for arm, recs in arms.items()}
    for arm, k in networks.items():
        if k > 1:  # a recipe's arm: its networks one after the other, each over the seeds
            arm_data[arm]["networks"] = k
            arm_data[arm]["burned_total_by_network"] = np.reshape(arm_data[arm]["burned_total"], (k, -1)).tolist()
    summary = {
        "command": command, "config": cfg.to_dict(), "episodes": episodes, "seed": base_seed,
        "policy": str(policy_path or "default"), "rl_policy": str(rl_policy_path or "default"),
        **({"seed_set": seed_set_name, "seeds": seeds} if seed_set_name != "paper" else {}),
        **({"networks": {"hg": hg_nets, "rl": rl_nets}} if len(hg_nets) > 1 or len(rl_nets) > 1 else {}),
        "arms": arm_data,
        "coverage": {arm: coverage_at(a["seen_fraction_mean"]) for arm, a in arm_data.items()},
        "coverage_paper": {str(t): v for t, v in FIG7.items()},
        "paired": paired(arm_data),
        "paired_vs_levy": {a: v for a, v in paired(arm_data, "levy").items() if a in ("rl", "hg", "heuristic")},
        "success_vs_limit": success_curve(arm_data, cfg.world.grid),
        "lambda_study": {str(lam): arm_of_lambda(cfg, lam) for lam in LAMBDAS},
        "swarm_size_study": {str(d): arm_of_size(cfg, d) for d in SWARM_SIZES},
        "success_limit": cfg.metrics.burned_limit(cfg.world.grid),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    (out / "table2.md").write_text(table2(summary))
    (out / "report.md").write_text(report(summary))
    figures(summary, shots, cfg, out)
    return summary


def replot(out: str | Path) -> dict:
    """Recompute the derived fields of DIR/summary.json (paired, coverage, success curve) and rewrite
    report.md, table2.md and every figure but Fig. 9 (which needs an episode's fields), without new episodes."""
    out = Path(out)
    summary = json.loads((out / "summary.json").read_text())
    arms = summary["arms"]
    summary["coverage"] = {arm: coverage_at(a["seen_fraction_mean"]) for arm, a in arms.items()}
    summary["paired"] = paired(arms)
    summary["paired_vs_levy"] = {a: v for a, v in paired(arms, "levy").items() if a in ("rl", "hg", "heuristic")}
    summary["success_vs_limit"] = success_curve(arms, summary["config"]["world"]["grid"])
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    (out / "table2.md").write_text(table2(summary))
    (out / "report.md").write_text(report(summary))
    from core.config import from_dict

    figures(summary, {}, from_dict(summary["config"]), out)
    return summary


def report(summary: dict) -> str:
    """Every number docs/RESULTS.md quotes from this experiment, as tables generated from summary.json."""
    arms = summary["arms"]
    main = [a for a in ("heuristic", "levy", "rl", "hg") if a in arms]
    n = summary["episodes"]
    lines = [f"# experiment paper: {n} episodes per arm, the same seeds for every arm", "",
             f"Command: `{' '.join(summary.get('command') or ['emberswarm', 'experiment', 'paper'])}`", "",
             "## Burned cells per 100-tick interval (mean), total, payload, success", "",
             "| algorithm | " + " | ".join(f"{k * 100}–{(k + 1) * 100}" for k in range(len(
                 arms[main[0]]["summary"]["burned_per_interval_mean"]))) + " | total (mean) | balls (mean) | "
             f"success (< {summary['success_limit']}) | paper success |",
             "|---|" + "---|" * (len(arms[main[0]]["summary"]["burned_per_interval_mean"]) + 4)]
    for a in main:
        s = arms[a]["summary"]
        lines.append(f"| {LABELS[a]} | " + " | ".join(f"{v:.0f}" for v in s["burned_per_interval_mean"])
                     + f" | {np.mean(arms[a]['burned_total']):.0f} | {sum(s['payload_per_interval_mean']):.1f} | "
                     f"{sum(arms[a]['success'])}/{len(arms[a]['success'])} | {PAPER_SUCCESS[a]}/20 |")
    lines += ["", "## Payload (balls dropped) per interval, mean (cf. Fig. 5)", "",
              "| algorithm | " + " | ".join(f"{k * 100}–{(k + 1) * 100}" for k in range(len(
                  arms[main[0]]["summary"]["payload_per_interval_mean"]))) + " |",
              "|---|" + "---|" * len(arms[main[0]]["summary"]["payload_per_interval_mean"])]
    for a in main:
        balls = arms[a]["summary"]["payload_per_interval_mean"]
        lines.append(f"| {LABELS[a]} | " + " | ".join(f"{v:.1f}" for v in balls) + " |")
    lines += ["", "## Paired difference of burned cells against the heuristic (and rl/hg against Lévy; same seeds)",
              "", "| comparison | mean difference of burned cells | 95 % bootstrap CI | seeds where the first burns"
              " less |",
              "|---|---|---|---|"]
    rows = [*summary["paired"].items(), *summary.get("paired_vs_levy", {}).items()]
    for arm, p in rows:
        arm = f"{arm} − {p['reference']}"
        lo, hi = p["ci95"]
        lines.append(f"| {arm} | {p['mean']:+.0f} | [{lo:+.0f}, {hi:+.0f}] | {p['lower_than_reference']}/{p['n']} |")
    recipes = {arm: p for arm, p in summary["paired"].items() if "per_network_mean" in p}
    if recipes:
        lines += ["", "## Recipes: each network's mean difference against the heuristic (the training-seed spread)",
                  "", "| arm | networks | mean | 95 % CI (networks and seeds resampled) | per network |",
                  "|---|---|---|---|---|"]
        for arm, p in recipes.items():
            lo, hi = p["ci95"]
            per = ", ".join(f"{v:+.0f}" for v in p["per_network_mean"])
            lines.append(f"| {arm} | {p['networks']} | {p['mean']:+.0f} | [{lo:+.0f}, {hi:+.0f}] | {per} |")
    lines += ["", "## Coverage: seen fraction after t ticks (mean; cf. Fig. 7)", "",
              "| arm | t = 51 | t = 151 | t = 351 |", "|---|---|---|---|"]
    for arm in [*main, "paper"]:
        cov = summary["coverage_paper"] if arm == "paper" else summary["coverage"][arm]
        label = "paper, Fig. 7 (HG-MADQN)" if arm == "paper" else LABELS[arm]
        lines.append(f"| {label} | " + " | ".join(f"{100 * cov[t]:.1f} %" for t in ("51", "151", "351")) + " |")
    lines += ["", "## λ study and swarm size (HG-MADQN), mean burned total and success", "",
              "| study | value | arm | total (mean) | success |", "|---|---|---|---|---|"]
    for study, key in (("λ", "lambda_study"), ("drones", "swarm_size_study")):
        for value, arm in summary[key].items():
            if arm in arms:
                lines.append(f"| {study} | {value} | {arm} | {np.mean(arms[arm]['burned_total']):.0f} | "
                             f"{sum(arms[arm]['success'])}/{len(arms[arm]['success'])} |")
    curve = summary["success_vs_limit"]
    lines += ["", "## Success over the burned-cell limit (share of missions below each limit)", "",
              "| limit | " + " | ".join(LABELS[a] for a in main) + " |", "|---|" + "---|" * len(main)]
    for i, lim in enumerate(curve["limits"]):
        if i % 10 == 0:
            lines.append(f"| {lim} | " + " | ".join(f"{100 * curve[a][i]:.0f} %" for a in main) + " |")
    return "\n".join(lines) + "\n"


def table2(summary: dict) -> str:
    lines = ["# Table 2: std of burned cells per 100-tick interval (ours / paper)", "",
             "| interval | " + " | ".join(LABELS[a] for a in PAPER_TABLE2) + " |",
             "|---|" + "---|" * len(PAPER_TABLE2)]
    ours = {a: summary["arms"][a]["summary"]["burned_per_interval_std"] for a in PAPER_TABLE2 if a in summary["arms"]}
    n = max(len(v) for v in ours.values())
    for i in range(n):
        cells = []
        for a, paper in PAPER_TABLE2.items():
            v = ours.get(a, [])
            mine = f"{v[i]:.1f}" if i < len(v) else "–"
            theirs = f"{paper[i]:.1f}" if i < len(paper) else "–"
            cells.append(f"{mine} / {theirs}")
        lines.append(f"| {i * 100}–{(i + 1) * 100} | " + " | ".join(cells) + " |")
    lines += ["", f"Ours: population std over {summary['episodes']} episodes per algorithm, the same seeds for "
              "every algorithm. Paper: Dutceac & Vizitiu 2026, Table 2."]
    return "\n".join(lines) + "\n"


def figures(summary: dict, shots: dict, cfg: Config, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    arms = summary["arms"]
    main = [a for a in ("heuristic", "levy", "rl", "hg") if a in arms]

    def per_interval(key: str, fname: str, ylabel: str, title: str) -> None:
        fig, ax = plt.subplots(figsize=(7, 4))
        width = 0.8 / len(main)
        for i, a in enumerate(main):
            mean = np.array(arms[a]["summary"][f"{key}_mean"])
            x = np.arange(mean.size)
            err = np.array(arms[a][key]).std(axis=0)
            ax.bar(x + i * width, mean, width, yerr=err, capsize=2, label=LABELS[a])
        ax.set_xticks(np.arange(mean.size) + 0.4 - width / 2,
                      [f"{k * 100}–{(k + 1) * 100}" for k in range(mean.size)])
        ax.set_xlabel("ticks")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend()
        ax.grid(axis="y", alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=120)
        plt.close(fig)

    per_interval("burned_per_interval", "fig4_burned_per_interval.png", "mean burned cells per 100 ticks",
                 "Burned cells per interval (cf. Fig. 4)")
    per_interval("payload_per_interval", "fig5_payload_per_interval.png", "mean balls dropped per 100 ticks",
                 "Payload used per interval (cf. Fig. 5)")

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ours = [sum(arms[a]["success"]) for a in main]
    x = np.arange(len(main))
    ax.bar(x - 0.2, ours, 0.4, label=f"ours ({summary['episodes']} missions)")
    ax.bar(x + 0.2, [PAPER_SUCCESS[a] for a in main], 0.4, label="paper (20 missions)")
    ax.set_xticks(x, [LABELS[a] for a in main])
    ax.set_ylabel("missions completed")
    ax.set_title(f"Success: fewer than {summary['success_limit']} cells burned (cf. Fig. 6)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig6_missions_completed.png", dpi=120)
    plt.close(fig)

    def study(mapping: dict, fname: str, label: str, title: str) -> None:
        fig, ax = plt.subplots(figsize=(7, 4))
        for key, arm in mapping.items():
            if arm in arms:
                mean = arms[arm]["summary"]["burned_per_interval_mean"]
                ax.plot(np.arange(len(mean)) * 100 + 50, mean, marker="o", label=f"{label} = {key}")
        ax.set_xlabel("tick (interval centre)")
        ax.set_ylabel("mean burned cells per 100 ticks")
        ax.set_title(title)
        if ax.lines:  # a run of some arms only (--arms) may fly none of a study's
            ax.legend()
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=120)
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for a in main:
        seen = arms[a]["seen_fraction_mean"]
        ax.plot(np.arange(1, len(seen) + 1), np.array(seen) * 100, label=LABELS[a])
    paper = summary["coverage_paper"]
    ax.scatter([int(t) for t in paper], [100 * v for v in paper.values()], c="k", marker="*", s=80, zorder=5,
               label="paper, Fig. 7 (HG-MADQN)")
    ax.set_xlabel("tick")
    ax.set_ylabel("seen cells (% of the map)")
    ax.set_title(f"Coverage, mean of {summary['episodes']} episodes (cf. Fig. 7)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "fig7_coverage.png", dpi=120)
    plt.close(fig)

    curve = summary["success_vs_limit"]
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for a in main:
        ax.step(curve["limits"], np.array(curve[a]) * 100, where="post", label=LABELS[a])
    ax.axvline(summary["success_limit"], c="gray", ls=":", label=f"default limit ({summary['success_limit']})")
    ax.set_xlabel("burned-cell limit (a mission succeeds below it)")
    ax.set_ylabel("missions completed (%)")
    ax.set_title("Success over the burned-cell limit (cf. Fig. 6)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "success_vs_limit.png", dpi=120)
    plt.close(fig)

    study(summary["swarm_size_study"], "fig8_swarm_size.png", "drones", "Swarm size, HG-MADQN (cf. Fig. 8)")
    study(summary["lambda_study"], "lambda_study.png", "λ", "Fusion weight λ (0 = heuristic, 1 = RL)")

    if shots:
        ticks = sorted(shots)
        fig, axes = plt.subplots(2, len(ticks), figsize=(4 * len(ticks), 7.5), squeeze=False)
        for j, t in enumerate(ticks):
            for i, (field, cmap) in enumerate((("rho_cov", "Blues"), ("rho_fire", "hot_r"))):
                ax = axes[i, j]
                im = ax.imshow(shots[t][field], origin="lower", cmap=cmap, vmin=0, vmax=cfg.pheromone.cap)
                ax.scatter(shots[t]["x"], shots[t]["y"], s=2, c="k")
                ax.set_title(f"{field}, t = {t}")
                ax.set_xticks([])
                ax.set_yticks([])
            fig.colorbar(im, ax=axes[:, j].tolist(), shrink=0.6)
        fig.suptitle("Pheromone fields of one HG-MADQN episode (cf. Fig. 9); dots are drones")
        fig.savefig(out / "fig9_pheromone_snapshots.png", dpi=110)
        plt.close(fig)


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (
    flag("--arms", help="only these arms of the protocol, e.g. hg,lambda_0.25,lambda_0.75 (the heuristic and Lévy "
                        "always fly)"),
    flag("--policies", help="a recipe's networks for the hg arms (DIR/*.safetensors or DIR/*/policy.safetensors)"),
    flag("--rl-policies", help="a recipe's networks for the rl arm (as --policies)"),
    flag("--seed-set", choices=SEED_SETS, default="paper",
         help="the episode seeds (core.seeds): paper (episode_seed(--seed, k)), validation (every choice is made on "
              "it) or test (the final numbers, once)"),
    flag("--episodes", type=int, help="episodes per arm (default 20)"),
    flag("--replot", action="store_true", help="redraw figures and tables from DIR/summary.json"),
    flag("--policy", help="policy.safetensors for hg (default: models/hg-madqn.safetensors)"),
    flag("--rl-policy", help="policy.safetensors for the rl arm (default: models/madqn.safetensors)"),
)


def command(cfg: Config, args) -> dict:
    """`emberswarm experiment paper`: the protocol (or --replot), and the line it prints."""
    if args.replot:
        replot(args.out)
        return {"out": str(args.out), "replotted": True}
    if args.policy and args.policies:
        raise ConfigError("experiment paper takes --policy FILE or --policies DIR (a recipe), not both")
    if args.rl_policy and args.rl_policies:
        raise ConfigError("experiment paper takes --rl-policy FILE or --rl-policies DIR (a recipe), not both")
    summary = run_paper(cfg, args.out, args.episodes or 20, cfg.world.seed, policy_path=args.policy or args.policies,
                        sweep=sweep_of(args), progress=not args.quiet,
                        rl_policy_path=args.rl_policy or args.rl_policies, command=args.command_line,
                        seed_set_name=args.seed_set,
                        only_arms=csv_list(args.arms, str, "--arms") if args.arms else None)
    return {"out": str(args.out), "arms": {a: v["summary"]["success_rate"] for a, v in summary["arms"].items()}}
