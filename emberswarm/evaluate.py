"""`emberswarm evaluate`: fly policies and recipes on a named seed set, paired, and report their
differences against the heuristic with the crossed intervals of emberswarm.stats (issue 43).

Each positional ARM is ``NAME=ALGO[:PATH][,key=value...]``:

- ALGO is one of core.config.POLICIES; PATH (rl and hg) a policy file or a recipe's folder of networks
  (emberswarm.recipe), default the shipped model;
- keys: ``lambda`` (train.fusion_lambda), ``mode``, ``threshold``, ``alpha`` (the [fusion] section),
  ``epsilon`` (train.eval_epsilon).

``heuristic`` is always flown as the reference.  Every network of every arm flies every seed of the set (a
crossed design); episodes run as batches of worlds on the sweep's workers, each the bits it gives alone.
DIR/summary.json records what reproduces the table: the commit, each network's sha256, the seed set's
name, size and seeds, the time and the command; DIR/report.md is the table, generated from it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agent.factory import make_policy
from agent.learned import DEFAULT_MODEL, DEFAULT_RL_MODEL
from core.config import POLICIES, Config, ConfigError
from core.seeds import SET_SIZES, seed_set
from trainer.model_card import sha256
from world.episode import run_batch

from .recipe import recipe_difference, recipe_networks, recipe_paired
from .simulate import config_for_algo
from .stats import power
from .sweep import Sweep

REFERENCE = "heuristic"
ARM_KEYS = {"lambda": ("train", "fusion_lambda"), "mode": ("fusion", "mode"), "threshold": ("fusion", "threshold"),
            "alpha": ("fusion", "alpha"), "epsilon": ("train", "eval_epsilon")}
POWER_SIZES = (20, 50, 100, 200, 400)
REPO = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Arm:
    name: str
    algo: str
    path: str | None = None  # a policy file or a recipe folder (rl, hg)
    overrides: dict = field(default_factory=dict)  # section -> {key: value}

    def config(self, cfg: Config) -> Config:
        return config_for_algo(cfg.replace(**self.overrides) if self.overrides else cfg, self.algo)


def parse_arm(text: str) -> Arm:
    """``NAME=ALGO[:PATH][,key=value...]`` (module docstring), with errors that name the bad part."""
    name, sep, spec = text.partition("=")
    if not sep or not name or not spec:
        raise ConfigError(f"arm {text!r}: expected NAME=ALGO[:PATH][,key=value...]")
    head, *pairs = spec.split(",")
    algo, _, path = head.partition(":")
    if algo not in POLICIES:
        raise ConfigError(f"arm {name!r}: algorithm {algo!r} is not one of {list(POLICIES)}")
    if path and algo not in ("rl", "hg"):
        raise ConfigError(f"arm {name!r}: {algo} takes no policy file ({path!r})")
    overrides: dict = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or key not in ARM_KEYS:
            raise ConfigError(f"arm {name!r}: {pair!r} is not key=value with a key of {sorted(ARM_KEYS)}")
        section, cfg_key = ARM_KEYS[key]
        overrides.setdefault(section, {})[cfg_key] = value if key == "mode" else _number(name, key, value)
    return Arm(name, algo, path or None, overrides)


def _number(arm: str, key: str, value: str) -> float:
    try:
        return float(value)
    except ValueError:
        raise ConfigError(f"arm {arm!r}: {key} = {value!r} is not a number") from None


def commit() -> dict:
    """The commit this tree is at, and whether the tree differs from it (provenance)."""
    def git(*a: str) -> str:
        return subprocess.run(["git", *a], cwd=REPO, capture_output=True, text=True, check=False).stdout.strip()

    dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    return {"commit": git("rev-parse", "HEAD") or None, "dirty": dirty}


def _fly(args: tuple) -> list[tuple[str, int, int, dict]]:
    """One batch of one arm and network: (arm, network, episode, record) per episode."""
    cfg, arm, net_index, net_path, jobs = args
    c = arm.config(cfg)
    policy = make_policy(arm.algo, c, policy_path=net_path)
    seeds = [s for _, s in jobs]
    return [(arm.name, net_index, k, ep.record) for (k, _), ep in zip(jobs, run_batch(c, policy, seeds), strict=True)]


def networks_of(arm: Arm) -> list[str | None]:
    """The policy files that fly ``arm`` (None: a policy without one, or the shipped default)."""
    if arm.algo not in ("rl", "hg"):
        return [None]
    if arm.path is None:
        return [str(DEFAULT_RL_MODEL if arm.algo == "rl" else DEFAULT_MODEL)]
    return [str(p) for p in recipe_networks(arm.path)]


def evaluate(cfg: Config, arms: list[Arm], set_name: str, episodes: int | None, out: str | Path,
             sweep: Sweep | None = None, progress: bool = True, command: list[str] | None = None) -> dict:
    """Fly every arm's networks on the first ``episodes`` seeds of ``set_name`` (default: all of them) and
    write DIR/summary.json and DIR/report.md."""
    if set_name not in SET_SIZES:
        raise ConfigError(f"--seed-set {set_name!r} is not one of {sorted(SET_SIZES)}")
    size = SET_SIZES[set_name] if episodes is None else episodes
    if set_name != "paper" and size > SET_SIZES[set_name]:
        raise ConfigError(f"--episodes {size}: the {set_name} set holds {SET_SIZES[set_name]} seeds")
    names = [a.name for a in arms]
    if len(set(names)) != len(names):
        raise ConfigError(f"arm names must be unique, got {names}")
    if REFERENCE not in names:
        arms = [Arm(REFERENCE, REFERENCE), *arms]
    seeds = seed_set(set_name, size, cfg.world.seed)
    nets = {a.name: networks_of(a) for a in arms}
    sweep = sweep or Sweep()
    episodes_of = list(enumerate(seeds))
    jobs = [(cfg, a, i, p, tuple(chunk)) for a in arms for i, p in enumerate(nets[a.name])
            for chunk in _chunks(episodes_of, sweep.batch)]

    # The code and the networks as the run starts (later commits may land while it flies).
    started, provenance = time.time(), commit()
    hashes = {p: sha256(p) for paths in nets.values() for p in paths if p}
    by_arm: dict[str, dict[tuple[int, int], dict]] = {a.name: {} for a in arms}
    bar = tqdm(total=sum(len(j[4]) for j in jobs), desc="evaluate", unit="episode", file=sys.stderr,
               disable=not progress)
    for done in sweep.map(_fly, jobs):
        for name, i, k, rec in done:
            by_arm[name][(i, k)] = rec
        bar.update(len(done))
    bar.close()
    arm_data = {}
    for a in arms:
        recs = by_arm[a.name]
        k_nets = len(nets[a.name])
        table = [[recs[(i, k)] for k in range(size)] for i in range(k_nets)]
        arm_data[a.name] = {
            "algo": a.algo, "path": a.path, "overrides": a.overrides,
            "networks": [{"path": p, "sha256": hashes[p]} if p else None for p in nets[a.name]],
            "burned_total_by_network": [[r["burned_total"] for r in row] for row in table],
            "success_by_network": [[bool(r["success"]) for r in row] for row in table],
            "payload_by_network": [[float(sum(r["payload_per_interval"])) for r in row] for row in table],
            "burned_per_interval_mean": np.mean([[r["burned_per_interval"] for r in row] for row in table],
                                                axis=(0, 1)).tolist(),
        }
    summary = {"command": command, **provenance, "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)),
               "wall_s": round(time.time() - started, 1),
               "seed_set": {"name": set_name, "size": size, "seeds": seeds},
               "config": cfg.to_dict(), "reference": REFERENCE, "arms": arm_data}
    summary.update(derived(summary))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "report.md").write_text(report(summary))
    return summary


def _chunks(items: list, n: int) -> list[list]:
    return [items[i:i + n] for i in range(0, len(items), n)]


def derived(summary: dict) -> dict:
    """What summary.json derives from its burned cells: per arm the paired difference against the reference
    (crossed interval), its share of the reference's mean, the success rate; the paired SD and the power table."""
    arms = summary["arms"]
    ref = np.asarray(arms[summary["reference"]]["burned_total_by_network"], dtype=np.float64)[0]
    paired, rates = {}, {}
    for name, a in arms.items():
        burned = np.asarray(a["burned_total_by_network"], dtype=np.float64)
        rates[name] = {"success_rate": float(np.mean(a["success_by_network"])),
                       "burned_mean": float(burned.mean()), "payload_mean": float(np.mean(a["payload_by_network"]))}
        if name == summary["reference"]:
            continue
        p = recipe_paired(burned, ref)
        p["percent"] = 100.0 * p["mean"] / float(ref.mean())
        p["ci95_percent"] = [100.0 * v / float(ref.mean()) for v in p["ci95"]]
        paired[name] = {"reference": summary["reference"], **p}
    sd = [float(np.std(np.asarray(a["burned_total_by_network"], dtype=np.float64).mean(axis=0) - ref, ddof=1))
          for n, a in arms.items() if n != summary["reference"]]
    paired_sd = float(np.median(sd)) if sd else 0.0
    return {"paired": paired, "rates": rates, "paired_sd_median": paired_sd,
            "power": power(paired_sd, list(POWER_SIZES)) if paired_sd else []}


def compare(summary: dict, on: str, off: str, other: dict | None = None) -> dict:
    """Arm ``on`` of ``summary`` against arm ``off`` of ``other`` (default: the same summary), flown on the same
    seeds: the difference of their means and its crossed interval (emberswarm.stats.difference_ci)."""
    other = summary if other is None else other
    if other["seed_set"] != summary["seed_set"]:
        raise ValueError(f"{on} and {off} were not flown on the same seeds")
    a = np.asarray(summary["arms"][on]["burned_total_by_network"], dtype=np.float64)
    b = np.asarray(other["arms"][off]["burned_total_by_network"], dtype=np.float64)
    return {"on": on, "off": off, **recipe_difference(a, b), "n": int(a.shape[1])}


def report(summary: dict) -> str:
    s = summary["seed_set"]
    ref = summary["reference"]
    lines = [f"# evaluate: {len(summary['arms'])} arms on the {s['name']} set ({s['size']} seeds)", "",
             f"Command: `{' '.join(summary.get('command') or ['emberswarm', 'evaluate'])}`  ",
             f"Commit `{summary['commit']}`{' (tree modified)' if summary['dirty'] else ''}, {summary['time']}.", "",
             f"Burned cells against the {ref} on the same seeds; the interval resamples networks and seeds jointly "
             "(emberswarm.stats).", "",
             "| arm | networks | burned (mean) | − heuristic | 95 % CI | % of heuristic | seeds lower | success |",
             "|---|---|---|---|---|---|---|---|"]
    rates = summary["rates"]
    lines.append(f"| {ref} | 1 | {rates[ref]['burned_mean']:.0f} | | | | | {100 * rates[ref]['success_rate']:.0f} % |")
    for name, p in summary["paired"].items():
        lo, hi = p["ci95"]
        plo, phi = p["ci95_percent"]
        lines.append(f"| {name} | {p['networks']} | {rates[name]['burned_mean']:.0f} | {p['mean']:+.0f} | "
                     f"[{lo:+.0f}, {hi:+.0f}] | {p['percent']:+.1f} % [{plo:+.1f}, {phi:+.1f}] | "
                     f"{p['lower_than_reference']}/{p['n']} | {100 * rates[name]['success_rate']:.0f} % |")
    if summary["power"]:
        lines += ["", f"Power (paired SD {summary['paired_sd_median']:.0f} cells, the median over the arms): the "
                  "smallest true difference a set of each size detects 80 % of the time at 5 %.", "",
                  "| seeds | SE | smallest effect |", "|---|---|---|"]
        lines += [f"| {r['seeds']} | {r['se']:.0f} | {r['min_detectable_effect']:.0f} |" for r in summary["power"]]
    return "\n".join(lines) + "\n"
