"""What a network changes against the heuristic (issue 43): each network flown alone (lambda = 1) on training
seeds, and at every drone-tick whose move is the policy's, the heuristic's move and the network's Q-advantage
of its own move over it; split by whether fire is in the drone's sensing window.  Beside it, per episode, the
balls dropped, the returns to base and the burned cells of the network and of the heuristic on the same fires.

The advantage quantiles give the gated mode's thresholds a scale before any validation episode is flown.

``python -m emberswarm.experiments.fusion_probe --policies DIR --episodes 4 --out DIR``
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agent.heuristic import HeuristicPolicy, heuristic_scores
from agent.learned import FusionPolicy, load_qnet, network_features
from core.actions import policy_moves
from core.config import Config, load
from core.seeds import unreserved_training_seed
from world.episode import run_episode

from ..recipe import recipe_networks
from ..sweep import Sweep

PROBE_TRAINING_SEED = 97  # the training seed whose episodes are probed: no recipe trains with it
QUANTILES = (0.5, 0.75, 0.9, 0.95, 0.99)


class _Probe(FusionPolicy):
    """The network alone, greedy, recording the heuristic's move and the network's advantage at each row."""

    def __init__(self, cfg: Config, qnet) -> None:
        super().__init__(cfg, qnet, 1.0, 0.0, name="probe")
        self.rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (near fire, agree, advantage)

    def act(self, obs, seed):
        actions = super().act(obs, seed)
        own = policy_moves(obs.mode)
        if own.any():
            scores = heuristic_scores(obs, self.cfg, seed)
            h = np.argmax(scores, axis=1)[own]
            q = self.qnet.acting_values(network_features(obs.rows(own), self.observation_kind, self.cfg, seed,
                                                         scores[own]))
            best = actions.move[own]
            r = np.arange(len(q))
            self.rows.append((obs.burning[own].any(axis=(1, 2)), best == h, q[r, best] - q[r, h]))
        return actions


def _episode(args: tuple) -> dict:
    cfg, path, seed = args
    counts = {"drops": 0, "returns": 0}

    def on_tick(state, events) -> None:
        counts["drops"] += int(events.drops)
        counts["returns"] += int(events.serviced.sum())

    if path is None:
        rec = run_episode(cfg, HeuristicPolicy(cfg), seed, on_tick=on_tick).record
        return {"path": None, "seed": seed, "burned": rec["burned_total"], **counts}
    probe = _Probe(cfg, load_qnet(path))
    rec = run_episode(cfg, probe, seed, on_tick=on_tick).record
    near, agree, adv = (np.concatenate(x) for x in zip(*probe.rows, strict=True))
    return {"path": path, "seed": seed, "burned": rec["burned_total"], **counts,
            "near": {"rows": int(near.sum()), "agree": int((agree & near).sum())},
            "far": {"rows": int((~near).sum()), "agree": int((agree & ~near).sum())},
            "advantage_quantiles": {str(p): float(np.quantile(adv[~agree], p)) if (~agree).any() else 0.0
                                    for p in QUANTILES},
            "advantage_all": {str(p): float(np.quantile(adv, p)) for p in QUANTILES}}


def probe(cfg: Config, policies: str, episodes: int, out: str | Path, workers: int | None = None) -> dict:
    nets = [str(p) for p in recipe_networks(policies)]
    seeds = [unreserved_training_seed(PROBE_TRAINING_SEED, k) for k in range(episodes)]
    jobs = [(cfg, p, s) for p in [None, *nets] for s in seeds]
    rows = list(tqdm(Sweep(workers=workers).map(_episode, jobs), total=len(jobs), desc="fusion probe",
                     file=sys.stderr))
    heur = {r["seed"]: r for r in rows if r["path"] is None}
    per_net = {}
    for p in nets:
        mine = [r for r in rows if r["path"] == p]
        near = sum(r["near"]["rows"] for r in mine)
        far = sum(r["far"]["rows"] for r in mine)
        per_net[p] = {
            "agree_near_fire": sum(r["near"]["agree"] for r in mine) / max(near, 1),
            "agree_far_from_fire": sum(r["far"]["agree"] for r in mine) / max(far, 1),
            "rows_near_fire_share": near / max(near + far, 1),
            "drops": float(np.mean([r["drops"] for r in mine])),
            "returns": float(np.mean([r["returns"] for r in mine])),
            "burned": float(np.mean([r["burned"] for r in mine])),
            "burned_minus_heuristic": float(np.mean([r["burned"] - heur[r["seed"]]["burned"] for r in mine])),
            "advantage_where_they_differ": {q: float(np.median([r["advantage_quantiles"][q] for r in mine]))
                                            for q in map(str, QUANTILES)}}
    summary = {"command": ["python", "-m", "emberswarm.experiments.fusion_probe", *sys.argv[1:]],
               "training_seed": PROBE_TRAINING_SEED, "seeds": seeds,
               "heuristic": {k: float(np.mean([r[k] for r in heur.values()])) for k in ("drops", "returns", "burned")},
               "networks": per_net}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m emberswarm.experiments.fusion_probe", description=__doc__)
    p.add_argument("--policies", required=True, help="a policy file or a recipe folder")
    p.add_argument("--config", help="scenario TOML (default: the paper's world)")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--workers", type=int)
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    print(json.dumps(probe(load(a.config), a.policies, a.episodes, a.out, a.workers), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
