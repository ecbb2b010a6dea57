"""`emberswarm experiment link-train`: does a policy trained under a degraded link fly better under it?

Every arm (a HG-MADQN network, or ``heuristic``) flies the same episodes (episode k uses
episode_seed(seed, k) in every arm: common random numbers) twice: under the scenario's link (``--link``,
e.g. ``loss=0.5``) and under the perfect link of the paper.  Each arm is compared with the first one by the
paired difference of burned cells (arm - first) with a 95 % t interval.  Writes DIR/summary.json and
DIR/tables.md.

An arm may be a recipe, ``NAME=DIR`` (its networks as `experiment paper --policies` reads them,
emberswarm.recipe): every network flies every seed, the arm's ``burned`` is the mean over its networks per
seed, and its differences also get the recipe's interval, which resamples networks and seeds.
"""

from __future__ import annotations

import json
import sys
from dataclasses import fields
from pathlib import Path

from tqdm import tqdm

from agent.heuristic import HeuristicPolicy
from agent.learned import hg_policy, load_qnet
from core.config import Config, ConfigError, LinkConfig
from core.counter_rng import episode_seed
from trainer.model_card import sha256
from world.episode import run_batch

from ..atomic import write_json
from ..flags import flag, sweep_of
from ..recipe import recipe_networks, recipe_paired
from ..stats import paired_difference
from ..sweep import Sweep

HEURISTIC = "heuristic"
CONDITIONS = ("link", "perfect")  # the scenario's link; the paper's perfect shared map
RECIPE_MARK = "†"  # tables.md: the interval of a recipe arm (networks and seeds resampled)


def parse_arms(spec: str, built_in: tuple[str, ...] = (HEURISTIC,), at_least: int = 2) -> dict[str, str | None]:
    """``shipped=models/hg-madqn.safetensors,lossy=DIR/policy.safetensors,heuristic`` -> name: path
    (None for a ``built_in`` policy, the heuristic by default; a path may be a recipe's folder)."""
    arms: dict[str, str | None] = {}
    for item in (s.strip() for s in spec.split(",") if s.strip()):
        name, sep, path = item.partition("=")
        if not sep and name not in built_in:
            names = " or ".join(repr(b) for b in built_in)
            raise ConfigError(f"--arms entry {item!r} must be NAME=POLICY.safetensors or {names}")
        if name in arms:
            raise ConfigError(f"--arms: arm {name!r} is given twice")
        if sep and not Path(path).exists():
            raise FileNotFoundError(f"--arms: policy file (or recipe folder) of arm {name!r} does not exist: {path!r}")
        if sep:
            recipe_networks(path)  # a folder must hold networks
        arms[name] = path if sep else None
    if len(arms) < at_least:
        need = "two arms to compare" if at_least == 2 else f"{at_least} arm(s)"
        raise ConfigError(f"--arms needs at least {need}, got {list(arms)}")
    return arms


def perfect_link(cfg: Config) -> Config:
    return cfg.replace(link={f.name: getattr(LinkConfig(), f.name) for f in fields(LinkConfig)})


def _jobs(batch: tuple[tuple[Config, str, int, str | None, str, int], ...]) -> list[tuple[str, str, int, int, int]]:
    """Episodes of one arm, network and condition, one per seed, flown as one batch (world.episode.run_batch)."""
    cfg, arm, net, path, condition, _ = batch[0]
    c = cfg if condition == "link" else perfect_link(cfg)
    policy = hg_policy(c, load_qnet(path)) if path else HeuristicPolicy(c)
    seeds = [a[-1] for a in batch]
    return [(arm, condition, net, seed, ep.record["burned_total"])
            for seed, ep in zip(seeds, run_batch(c, policy, seeds), strict=True)]


def run_link_train(cfg: Config, out: str | Path, arms: dict[str, str | None], episodes: int = 10,
                   base_seed: int = 0, sweep: Sweep | None = None, progress: bool = True,
                   command: list[str] | None = None) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = [episode_seed(base_seed, k) for k in range(episodes)]
    nets = {a: [str(n) for n in recipe_networks(p)] if p else [None] for a, p in arms.items()}
    jobs = [(cfg, a, k, n, c, s) for c in CONDITIONS for a in arms for k, n in enumerate(nets[a]) for s in seeds]
    # condition -> arm -> (networks x seeds) burned cells
    by_net = {c: {a: [[0] * episodes for _ in nets[a]] for a in arms} for c in CONDITIONS}
    bar = tqdm(total=len(jobs), desc="experiment link-train", unit="episode", file=sys.stderr, disable=not progress)
    for arm, condition, net, seed, total in (sweep or Sweep()).map_batches(_jobs, jobs):
        by_net[condition][arm][net][seeds.index(seed)] = total
        bar.update(1)
    bar.close()
    first = next(iter(arms))
    summary = {
        "command": command, "config": cfg.to_dict(), "link": cfg.to_dict()["link"], "seed": base_seed,
        "episodes": episodes, "seeds": seeds,
        "arms": {a: _arm_files(p, nets[a]) for a, p in arms.items()},
        "reference": first,
        "conditions": {c: {a: _arm_result(by_net[c], a, first) for a in arms} for c in CONDITIONS},
    }
    write_json(out / "summary.json", summary)
    (out / "tables.md").write_text(tables(summary))
    return summary


def _arm_files(path: str | None, nets: list[str | None]) -> dict:
    """An arm's policy as given and each of its networks with its sha256 (each file read once); ``sha256`` of the
    arm is its file's when it names one file."""
    networks = [{"policy": n, "sha256": sha256(n) if n else None} for n in nets]
    single = path is not None and Path(path).is_file()
    return {"policy": path, "sha256": networks[0]["sha256"] if single else None, "networks": networks}


def _arm_result(by_net: dict[str, list[list[int]]], arm: str, first: str) -> dict:
    """One arm's burned cells under one condition, and its paired differences against the reference arm (and,
    for a recipe, the recipe's interval over networks and seeds against the reference and the heuristic)."""
    runs = by_net[arm]
    burned = _mean_burned(runs)
    reference = _mean_burned(by_net[first])
    out = {"burned": burned, "burned_mean": sum(burned) / len(burned),
           "minus_reference": None if arm == first else paired_difference(burned, reference)}
    if len(runs) > 1:
        out["burned_by_network"] = runs
        out["recipe_minus_reference"] = None if arm == first else recipe_paired(runs, reference)
        if HEURISTIC in by_net:
            out["recipe_minus_heuristic"] = recipe_paired(runs, by_net[HEURISTIC][0])
    return out


def _mean_burned(runs: list[list[int]]) -> list[float] | list[int]:
    return runs[0] if len(runs) == 1 else [sum(col) / len(runs) for col in zip(*runs, strict=True)]


def link_label(link: dict) -> str:
    keys = ("mode", "loss", "latency", "jitter", "range", "smoke", "bandwidth")
    default = LinkConfig()
    parts = [f"{k}={link[k]:g}" if isinstance(link[k], float) else f"{k}={link[k]}" for k in keys
             if k in link and link[k] != getattr(default, k)]
    return ", ".join(parts) or "perfect"


def tables(summary: dict) -> str:
    """DIR/tables.md: burned cells per arm and link, paired against the reference arm and (when an arm is
    the heuristic) against the heuristic, from summary.json alone."""
    ref, n, conds = summary["reference"], summary["episodes"], summary["conditions"]
    header = " | ".join(link_label(summary["link"]) if c == "link" else "perfect link" for c in CONDITIONS)
    lines = [f"Burned cells, mean over the same {n} seeds; in brackets the paired difference with its 95 % t "
             "interval (negative: the arm burned less).", "",
             f"Against `{ref}`:", "", f"| arm | {header} |", "|---|" + "---|" * len(CONDITIONS)]
    recipes = {a: len(v["networks"]) for a, v in summary["arms"].items() if len(v.get("networks", [])) > 1}
    if recipes:
        named = ", ".join(f"`{a}` ({k} networks)" for a, k in recipes.items())
        lines[1:1] = ["", f"Recipes: {named}; their burned cells are the mean over their networks, and "
                      f"{RECIPE_MARK} marks the recipe's 95 % bootstrap interval, which resamples networks and seeds."]
    lines += [f"| {arm} | " + " | ".join(_cell(conds[c], arm, ref, ref) for c in CONDITIONS) + " |"
              for arm in summary["arms"]]
    if HEURISTIC in summary["arms"] and ref != HEURISTIC:
        lines += ["", "Against the heuristic:", "", f"| arm | {header} |", "|---|" + "---|" * len(CONDITIONS)]
        lines += [f"| {arm} | " + " | ".join(_cell(conds[c], arm, HEURISTIC, ref) for c in CONDITIONS) + " |"
                  for arm in summary["arms"] if arm != HEURISTIC]
    return "\n".join(lines) + "\n"


def _cell(cond: dict, arm: str, base: str, reference: str) -> str:
    mean = f"{cond[arm]['burned_mean']:.0f}"
    if arm == base:
        return mean
    recipe = cond[arm].get("recipe_minus_reference" if base == reference else "recipe_minus_heuristic")
    d = recipe or paired_difference(cond[arm]["burned"], cond[base]["burned"])
    return f"{mean} ({d['mean']:+.0f} [{d['ci95'][0]:+.0f}, {d['ci95'][1]:+.0f}]{RECIPE_MARK if recipe else ''})"


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (
    flag("--arms", help="NAME=POLICY.safetensors, NAME=DIR (a recipe's networks, as --policies reads them) or "
                        "heuristic; the first is the reference (docs/COMMS.md, Training under the link)"),
    flag("--episodes", type=int, help="episodes per arm and condition (default 10)"),
    flag("--replot", action="store_true", help="redraw the tables from DIR/summary.json"),
)


def command(cfg: Config, args) -> dict:
    """`emberswarm experiment link-train`: policies trained under a link, flown under it; the line it prints."""
    if args.replot:
        summary = json.loads((Path(args.out) / "summary.json").read_text())
        (Path(args.out) / "tables.md").write_text(tables(summary))
        return {"out": str(args.out), "replotted": True}
    if args.arms is None:
        raise ConfigError("experiment link-train needs --arms NAME=POLICY.safetensors,... (at least two)")
    summary = run_link_train(cfg, args.out, parse_arms(args.arms), episodes=args.episodes or 10,
                             base_seed=cfg.world.seed, sweep=sweep_of(args), progress=not args.quiet,
                             command=args.command_line)
    return {"out": str(args.out), "burned_mean": {
        c: {a: round(v["burned_mean"], 1) for a, v in arms.items()} for c, arms in summary["conditions"].items()}}
