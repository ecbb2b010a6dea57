"""`emberswarm experiment ablation`: each reading of issue 11 on and off, on the paper protocol's 20 seeds.

Every row compares two arms on the same seeds (common random numbers) and reports the paired difference
of burned cells (on - off) with a 95 % bootstrap interval.  The world readings (sensing footprint, border
of Eq. 4) are measured with the heuristic, which needs no training.  The learning readings are measured
with HG-MADQN (lambda = 0.5) flown by networks trained with the same training seed under our extended
reading (scenarios/ablation/extended.toml, "ours") and under that file with one option, or all of them
(= scenarios/train.toml), switched back to the paper's reading (scenarios/ablation/*.toml); ``--policies
DIR`` holds them as ``<name>.safetensors``, or as a recipe's folder ``<name>/`` of networks (emberswarm.recipe):
a row is then the difference of the two recipes' means, its interval over their networks and the seeds.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agent.heuristic import HeuristicPolicy
from agent.learned import hg_policy, load_qnet
from core.config import Config, ConfigError
from core.counter_rng import episode_seed
from trainer.model_card import sha256
from world.episode import run_batch

from ..flags import flag, sweep_of
from ..recipe import recipe_difference, recipe_networks
from ..sweep import Sweep
from .sensing import sensing_reading

# name: (what the option is, arm with the option on, arm with it off)
ROWS = {
    "sensing_footprint": ("seen footprint, N_new window and R_new window 7x7 (ours) vs 5x5 (the paper's "
                          "printed patch)", "heuristic_r3", "heuristic_r2"),
    "border": ("Eq. 4 border reflecting vs absorbing (ours = absorbing, chosen on Fig. 7)",
               "heuristic_reflecting", "heuristic_r3"),
    "observation": ("observation.kind extended vs paper (HG-MADQN, both trained with reward extinguished)",
                    "hg_ours", "hg_obs_paper"),
    "reward": ("reward.kind extinguished vs paper (HG-MADQN, both trained with the extended observation)",
               "hg_ours", "hg_reward_paper"),
    "all": ("our training reading (extended, extinguished, double DQN, Huber, clipping) vs the paper's "
            "(54 inputs, R_fire per contact tick, Eq. 5 MSE)", "hg_ours", "hg_paper_dqn"),
}
POLICY_FILES = {"hg_ours": "hg_ours.safetensors", "hg_obs_paper": "obs_paper.safetensors",
                "hg_reward_paper": "reward_paper.safetensors", "hg_paper_dqn": "paper_dqn.safetensors"}


def arm_config(cfg: Config, arm: str) -> Config:
    if arm == "heuristic_r2":
        return sensing_reading(cfg, 2)
    if arm == "heuristic_reflecting":
        return cfg.replace(pheromone={"boundary": "reflecting"})
    return cfg


def _jobs(batch: tuple[tuple[Config, str, str | None, int, int], ...]) -> list[tuple[str, int, int, int]]:
    """Episodes of one arm and network, one per seed, flown as one batch (world.episode.run_batch)."""
    cfg, arm, policy_path, net, _ = batch[0]
    c = arm_config(cfg, arm)
    policy = hg_policy(c, load_qnet(policy_path)) if policy_path else HeuristicPolicy(c)
    seeds = [a[-1] for a in batch]
    return [(arm, net, seed, ep.record["burned_total"]) for seed, ep in zip(seeds, run_batch(c, policy, seeds),
                                                                           strict=True)]


def arm_networks(policies: Path, arm: str) -> list[str | None]:
    """The networks that fly ``arm``: [None] (the heuristic), its file, or its recipe folder's networks."""
    if arm not in POLICY_FILES:
        return [None]
    file = policies / POLICY_FILES[arm]
    folder = file.with_suffix("")
    if folder.is_dir():
        return [str(p) for p in recipe_networks(folder)]
    if not file.exists():
        raise FileNotFoundError(f"ablation arm {arm!r} needs {file} (or a recipe folder {folder}/)")
    return [str(file)]


def run_ablation(cfg: Config, out: str | Path, policies: str | Path, episodes: int = 20, base_seed: int = 0,
                 sweep: Sweep | None = None, progress: bool = True, command: list[str] | None = None) -> dict:
    out, policies = Path(out), Path(policies)
    out.mkdir(parents=True, exist_ok=True)
    arms = sorted({a for _, on, off in ROWS.values() for a in (on, off)})
    nets = {a: arm_networks(policies, a) for a in arms}
    seeds = [episode_seed(base_seed, k) for k in range(episodes)]
    jobs = [(cfg, a, p, k, s) for a in arms for k, p in enumerate(nets[a]) for s in seeds]
    burned: dict[str, dict[tuple[int, int], int]] = {a: {} for a in arms}
    bar = tqdm(total=len(jobs), desc="experiment ablation", unit="episode", file=sys.stderr, disable=not progress)
    for arm, net, seed, total in (sweep or Sweep()).map_batches(_jobs, jobs):
        burned[arm][net, seed] = total
        bar.update(1)
    bar.close()
    by_net = {a: np.array([[burned[a][k, s] for s in seeds] for k in range(len(nets[a]))]) for a in arms}
    rows = {}
    for name, (what, on, off) in ROWS.items():
        rows[name] = {"what": what, "on": on, "off": off, "mean_on": float(by_net[on].mean()),
                      "mean_off": float(by_net[off].mean()), **recipe_difference(by_net[on], by_net[off]),
                      "n": len(seeds)}
    single = all(len(n) == 1 for n in nets.values())
    summary = {"command": command, "episodes": episodes, "seeds": seeds,
               "policies": {a: ({"path": n[0], "sha256": sha256(n[0])} if len(n) == 1 else
                                [{"path": p, "sha256": sha256(p)} for p in n]) for a, n in nets.items() if n[0]},
               "burned_total": {a: (by_net[a][0].tolist() if single else by_net[a].mean(axis=0).tolist())
                                for a in arms}, "rows": rows, "config": cfg.to_dict()}
    if not single:
        summary["burned_total_by_network"] = {a: by_net[a].tolist() for a in arms}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    (out / "table.md").write_text(table(summary))
    return summary


def table(summary: dict) -> str:
    lines = ["| option (on vs off) | mean burned, on | mean burned, off | paired on - off | 95 % CI | on lower |",
             "|---|---|---|---|---|---|"]
    for r in summary["rows"].values():
        lo, hi = r["ci95"]
        lines.append(f"| {r['what']} | {r['mean_on']:.0f} | {r['mean_off']:.0f} | {r['paired_mean']:+.0f} | "
                     f"[{lo:+.0f}, {hi:+.0f}] | {r['on_lower']}/{r['n']} |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (
    flag("--policies", help="folder of the trained networks (docs/RESULTS.md, Ablations)"),
    flag("--episodes", type=int, help="episodes per row (default 20)"),
)


def command(cfg: Config, args) -> dict:
    """`emberswarm experiment ablation`: each row against HG-MADQN, paired, and the line it prints."""
    if args.policies is None:
        raise ConfigError("experiment ablation needs --policies DIR (hg_ours, obs_paper, reward_paper, paper_dqn)")
    summary = run_ablation(cfg, args.out, args.policies, episodes=args.episodes or 20, base_seed=cfg.world.seed,
                           sweep=sweep_of(args), progress=not args.quiet, command=args.command_line)
    return {"out": str(args.out), "rows": {k: round(v["paired_mean"], 1) for k, v in summary["rows"].items()}}
