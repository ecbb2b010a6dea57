"""How far Q-networks stray from the heuristic, on the states the heuristic itself visits.

``python -m emberswarm.anchor_check NAME=POLICY.safetensors ... --seed 7 --ticks 200 --out F.json``

The heuristic flies one training-seed episode (``unreserved_training_seed(--seed, 0)``: never a
validation, test or paper seed); at every ``--every``-th tick each drone's guided input is kept.  Per network
it reports how often its greedy move (what a drone flies when the RL action is drawn, exploration aside) is
the heuristic's, over all drone-ticks and over those with fire pheromone in the 5x5 patch.  For a
``policy.residual`` network it also splits Q into the prior and the learned part and reports their mean
correlation across the 8 moves: near -1 means the learned part cancels the prior, so the anchor is gone.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from agent.heuristic import HeuristicPolicy, heuristic_scores
from agent.learned import load_qnet, network_features
from agent.qnetwork import NumpyQNetwork
from core.config import Config
from core.observation import residual_prior
from core.seeds import unreserved_training_seed
from world.engine import Engine


def heuristic_states(cfg: Config, seed: int, ticks: int, every: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Guided inputs (M, 78), the heuristic's moves (M,) and whether fire pheromone is in the patch (M,)."""
    engine, policy = Engine(cfg, seed), HeuristicPolicy(cfg)
    xs, moves, fire = [], [], []
    for t in range(ticks):
        obs = engine.observe()
        if t % every == 0:
            xs.append(network_features(obs, "guided", cfg, seed))
            moves.append(np.argmax(heuristic_scores(obs, cfg, seed), axis=1))
            fire.append(obs.rho_fire.reshape(len(obs), -1).max(axis=1) > 0)
        engine.tick(lambda o: policy.act(o, seed), obs=obs)
    return np.concatenate(xs), np.concatenate(moves), np.concatenate(fire)


def _row_corr(a: np.ndarray, b: np.ndarray) -> float:
    """Mean over rows of the Pearson correlation of a[i] and b[i] (rows where either is constant left out)."""
    a, b = a - a.mean(axis=1, keepdims=True), b - b.mean(axis=1, keepdims=True)
    den = np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1))
    ok = den > 0
    return float(np.mean((a * b).sum(axis=1)[ok] / den[ok])) if ok.any() else float("nan")


def check(qnet: NumpyQNetwork, x: np.ndarray, moves: np.ndarray, fire: np.ndarray) -> dict:
    greedy = qnet.greedy(x)
    out = {"states": int(len(x)), "states_near_fire": int(fire.sum()),
           "agreement": round(float(np.mean(greedy == moves)), 4),
           "agreement_near_fire": round(float(np.mean(greedy[fire] == moves[fire])), 4) if fire.any() else None}
    if qnet.residual_scale > 0:
        prior = residual_prior(x, qnet.residual_scale)
        q = qnet.q_values(x)
        learned = q - prior if qnet.residual_in == "q" else q
        out |= {"residual_in": qnet.residual_in, "residual_scale": float(qnet.residual_scale),
                "corr_learned_prior": round(_row_corr(learned, prior), 4),
                "learned_range_mean": round(float(np.mean(np.ptp(learned, axis=1))), 4),
                "prior_range_mean": round(float(np.mean(np.ptp(prior, axis=1))), 4)}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m emberswarm.anchor_check", description=__doc__.split("\n\n")[0])
    p.add_argument("arms", nargs="+", help="NAME=POLICY.safetensors (guided-input networks)")
    p.add_argument("--seed", type=int, default=7, help="training seed of the heuristic's episode")
    p.add_argument("--ticks", type=int, default=200)
    p.add_argument("--every", type=int, default=5, help="keep the states of every k-th tick")
    p.add_argument("--out", required=True)
    argv = sys.argv[1:] if argv is None else argv
    args = p.parse_args(argv)
    arms = dict(a.split("=", 1) for a in args.arms)
    if not all(arms.values()) or len(arms) != len(args.arms):
        p.error(f"each arm must be NAME=POLICY.safetensors with a unique NAME, got {args.arms}")
    cfg = Config().replace(observation={"kind": "guided"})
    seed = unreserved_training_seed(args.seed, 0)
    x, moves, fire = heuristic_states(cfg, seed, args.ticks, args.every)
    result = {"command": "python -m emberswarm.anchor_check " + " ".join(argv), "episode_seed": seed,
              "ticks": args.ticks, "every": args.every,
              "arms": {name: {"policy": path, **check(load_qnet(path), x, moves, fire)} for name, path in arms.items()}}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    print(json.dumps(result["arms"], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
