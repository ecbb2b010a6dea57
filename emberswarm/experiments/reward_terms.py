"""`emberswarm experiment reward-terms`: where a policy's return comes from, term by term.

Every arm (``heuristic``, ``levy``, or ``NAME=POLICY.safetensors``, a network flown as pure RL, lambda 1,
greedy) flies the same training-seed episodes (``training_seed(--seed, k)``: never a validation, test or
paper seed, so what is learned here informs a choice without touching them).  Per drone and episode it
sums each term of the scenario's reward (world.reward.reward_terms: R_new, R_fire, R_overlap, R_collision,
R_edge, the team charge) and the raw counts behind them (cells newly and already seen in the reward window,
ticks in contact with fire, near another drone and on the border band, cells its drops put out, cells
charged), beside the burned cells.  It answers whether the reward a network climbs pays for what the
mission is judged on.  Writes DIR/summary.json and DIR/report.md.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agent.factory import make_policy
from agent.learned import FusionPolicy, load_qnet
from core.config import Config
from core.seeds import unreserved_training_seed
from trainer.model_card import sha256
from world.episode import run_batch
from world.reward import TERMS, reward_terms
from world.state import WorldState
from world.step import StepEvents

from ..atomic import write_json
from ..flags import flag, sweep_of
from ..sweep import Sweep
from .link_train import parse_arms as link_train_arms

BUILT_IN = ("heuristic", "levy")
COUNTS = ("newly_seen", "already_seen", "fire_contact", "near_drone", "edge", "put_out", "charged")


def parse_arms(spec: str) -> dict[str, str | None]:
    """``heuristic,trained=DIR/policy.safetensors`` -> name: path (None for a built-in policy)."""
    return link_train_arms(spec, BUILT_IN, at_least=1)


def episode_terms(cfg: Config, arm: str, path: str | None, seeds: list[int]) -> list[dict]:
    """Episodes of one arm, one per seed, flown as one batch (world.episode.run_batch): per drone, the summed
    reward terms and counts, and the burned cells."""
    policy = FusionPolicy(cfg, load_qnet(path), 1.0, 0.0, name=arm) if path else make_policy(arm, cfg)
    terms = [dict.fromkeys(TERMS, 0.0) for _ in seeds]
    counts = [dict.fromkeys(COUNTS, 0.0) for _ in seeds]
    n = cfg.drones.count

    def adder(k: int) -> Callable[[WorldState, StepEvents], None]:
        def add(state: WorldState, events: StepEvents) -> None:
            inputs = events.reward_inputs
            alive = state.alive
            for name, value in reward_terms(cfg.reward, inputs).items():
                terms[k][name] += float(np.sum(value * alive)) / n
            for name in COUNTS:
                if inputs.get(name) is not None:
                    counts[k][name] += float(np.sum(np.asarray(inputs[name], dtype=np.float64) * alive)) / n
        return add

    episodes = run_batch(cfg, policy, seeds, on_ticks=[adder(k) for k in range(len(seeds))])
    return [{"seed": seed, "burned": ep.record["burned_total"], "terms": terms[k], "return": sum(terms[k].values()),
             "counts": counts[k]} for k, (seed, ep) in enumerate(zip(seeds, episodes, strict=True))]


def _jobs(batch: tuple[tuple[Config, str, str | None, int], ...]) -> list[tuple[str, dict]]:
    cfg, arm, path, _ = batch[0]
    return [(arm, ep) for ep in episode_terms(cfg, arm, path, [a[-1] for a in batch])]


def run_reward_terms(cfg: Config, out: str | Path, arms: dict[str, str | None], episodes: int = 2,
                     train_seed: int = 0, sweep: Sweep | None = None, progress: bool = True,
                     command: list[str] | None = None) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = [unreserved_training_seed(train_seed, k) for k in range(episodes)]
    jobs = [(cfg, a, p, s) for a, p in arms.items() for s in seeds]
    got: dict[str, dict[int, dict]] = {a: {} for a in arms}
    bar = tqdm(total=len(jobs), desc="experiment reward-terms", unit="episode", file=sys.stderr,
               disable=not progress)
    for arm, ep in (sweep or Sweep()).map_batches(_jobs, jobs):
        got[arm][ep["seed"]] = ep
        bar.update(1)
    bar.close()
    summary = {"command": command, "config": cfg.to_dict(), "train_seed": train_seed, "seeds": seeds,
               "arms": {}}
    for arm, path in arms.items():
        eps = [got[arm][s] for s in seeds]
        summary["arms"][arm] = {
            "policy": path, "sha256": sha256(path) if path else None, "episodes": eps,
            "burned_mean": float(np.mean([e["burned"] for e in eps])),
            "return_mean": float(np.mean([e["return"] for e in eps])),
            "terms_mean": {t: float(np.mean([e["terms"][t] for e in eps])) for t in TERMS},
            "counts_mean": {c: float(np.mean([e["counts"][c] for e in eps])) for c in COUNTS}}
    write_json(out / "summary.json", summary)
    (out / "report.md").write_text(report(summary))
    return summary


def report(summary: dict) -> str:
    """DIR/report.md: per arm, the mean per drone and episode of each term and count, from summary.json."""
    arms = summary["arms"]
    lines = [f"Per drone and episode, mean over {len(summary['seeds'])} training-seed episodes "
             f"(training_seed({summary['train_seed']}, k)); networks fly as pure RL, greedy.", "",
             "| arm | burned | return | " + " | ".join(f"R_{t}" for t in TERMS) + " |",
             "|---|---|---|" + "---|" * len(TERMS)]
    for arm, a in arms.items():
        lines.append(f"| {arm} | {a['burned_mean']:.0f} | {a['return_mean']:+.2f} | "
                     + " | ".join(f"{a['terms_mean'][t]:+.2f}" for t in TERMS) + " |")
    lines += ["", "| arm | " + " | ".join(COUNTS) + " |", "|---|" + "---|" * len(COUNTS)]
    for arm, a in arms.items():
        lines.append(f"| {arm} | " + " | ".join(f"{a['counts_mean'][c]:.1f}" for c in COUNTS) + " |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (
    flag("--arms", help="heuristic, levy or NAME=POLICY.safetensors (flown as pure RL)"),
    flag("--episodes", type=int, help="training episodes per arm (default 2)"),
)


def command(cfg: Config, args) -> dict:
    """`emberswarm experiment reward-terms`: each policy's return split into the reward's terms; its line."""
    summary = run_reward_terms(cfg, args.out, parse_arms(args.arms or "heuristic"), episodes=args.episodes or 2,
                               train_seed=cfg.world.seed, sweep=sweep_of(args), progress=not args.quiet,
                               command=args.command_line)
    return {"out": str(args.out), "return": {a: round(v["return_mean"], 2) for a, v in summary["arms"].items()}}
