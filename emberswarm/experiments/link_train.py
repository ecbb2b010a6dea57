"""`emberswarm experiment link-train`: does a policy trained under a degraded link fly better under it?

Every arm (a HG-MADQN network, or ``heuristic``) flies the same episodes (episode k uses
episode_seed(seed, k) in every arm: common random numbers) twice: under the scenario's link (``--link``,
e.g. ``loss=0.5``) and under the perfect link of the paper.  Each arm is compared with the first one by the
paired difference of burned cells (arm - first) with a 95 % t interval.  Writes DIR/summary.json and
DIR/tables.md.
"""

from __future__ import annotations

import sys
from dataclasses import fields
from pathlib import Path

from tqdm import tqdm

from agent.heuristic import HeuristicPolicy
from agent.learned import hg_policy, load_qnet
from core.config import Config, ConfigError, LinkConfig
from core.counter_rng import episode_seed
from trainer.model_card import sha256
from world.episode import run_episode

from ..sweep import Sweep
from .comms import paired_difference, write_summary

HEURISTIC = "heuristic"
CONDITIONS = ("link", "perfect")  # the scenario's link; the paper's perfect shared map


def parse_arms(spec: str, built_in: tuple[str, ...] = (HEURISTIC,), at_least: int = 2) -> dict[str, str | None]:
    """``shipped=models/hg-madqn.safetensors,lossy=DIR/policy.safetensors,heuristic`` -> name: path
    (None for a ``built_in`` policy, the heuristic by default)."""
    arms: dict[str, str | None] = {}
    for item in (s.strip() for s in spec.split(",") if s.strip()):
        name, sep, path = item.partition("=")
        if not sep and name not in built_in:
            names = " or ".join(repr(b) for b in built_in)
            raise ConfigError(f"--arms entry {item!r} must be NAME=POLICY.safetensors or {names}")
        if name in arms:
            raise ConfigError(f"--arms: arm {name!r} is given twice")
        if sep and not Path(path).exists():
            raise FileNotFoundError(f"--arms: policy file of arm {name!r} does not exist: {path!r}")
        arms[name] = path if sep else None
    if len(arms) < at_least:
        need = "two arms to compare" if at_least == 2 else f"{at_least} arm(s)"
        raise ConfigError(f"--arms needs at least {need}, got {list(arms)}")
    return arms


def perfect_link(cfg: Config) -> Config:
    return cfg.replace(link={f.name: getattr(LinkConfig(), f.name) for f in fields(LinkConfig)})


def _job(args: tuple[Config, str, str | None, str, int]) -> tuple[str, str, int, int]:
    cfg, arm, path, condition, seed = args
    c = cfg if condition == "link" else perfect_link(cfg)
    policy = hg_policy(c, load_qnet(path)) if path else HeuristicPolicy(c)
    return arm, condition, seed, run_episode(c, policy, seed).record["burned_total"]


def run_link_train(cfg: Config, out: str | Path, arms: dict[str, str | None], episodes: int = 10,
                   base_seed: int = 0, sweep: Sweep | None = None, progress: bool = True,
                   command: list[str] | None = None) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = [episode_seed(base_seed, k) for k in range(episodes)]
    jobs = [(cfg, a, p, c, s) for c in CONDITIONS for a, p in arms.items() for s in seeds]
    burned: dict[str, dict[str, dict[int, int]]] = {c: {a: {} for a in arms} for c in CONDITIONS}
    bar = tqdm(total=len(jobs), desc="experiment link-train", unit="episode", file=sys.stderr, disable=not progress)
    for arm, condition, seed, total in (sweep or Sweep()).map(_job, jobs):
        burned[condition][arm][seed] = total
        bar.update(1)
    bar.close()
    first = next(iter(arms))
    summary = {
        "command": command, "config": cfg.to_dict(), "link": cfg.to_dict()["link"], "seed": base_seed,
        "episodes": episodes, "seeds": seeds,
        "arms": {a: {"policy": p, "sha256": sha256(p) if p else None} for a, p in arms.items()},
        "reference": first,
        "conditions": {c: {a: {"burned": [burned[c][a][s] for s in seeds],
                               "burned_mean": sum(burned[c][a].values()) / episodes,
                               "minus_reference": (None if a == first else paired_difference(
                                   [burned[c][a][s] for s in seeds], [burned[c][first][s] for s in seeds]))}
                           for a in arms} for c in CONDITIONS},
    }
    write_summary(out, summary)
    (out / "tables.md").write_text(tables(summary))
    return summary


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
    lines += [f"| {arm} | " + " | ".join(_cell(conds[c], arm, ref) for c in CONDITIONS) + " |"
              for arm in summary["arms"]]
    if HEURISTIC in summary["arms"] and ref != HEURISTIC:
        lines += ["", "Against the heuristic:", "", f"| arm | {header} |", "|---|" + "---|" * len(CONDITIONS)]
        lines += [f"| {arm} | " + " | ".join(_cell(conds[c], arm, HEURISTIC) for c in CONDITIONS) + " |"
                  for arm in summary["arms"] if arm != HEURISTIC]
    return "\n".join(lines) + "\n"


def _cell(cond: dict, arm: str, base: str) -> str:
    mean = f"{cond[arm]['burned_mean']:.0f}"
    if arm == base:
        return mean
    d = paired_difference(cond[arm]["burned"], cond[base]["burned"])
    return f"{mean} ({d['mean']:+.0f} [{d['ci95'][0]:+.0f}, {d['ci95'][1]:+.0f}])"
