"""`emberswarm sim`: E episodes in one process, all drones vectorised; results.json (and final.npz)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agent.factory import make_policy
from core import config as config_mod
from core.config import ALGOS
from emberswarm.atomic import write_json
from emberswarm.simulate import config_for_algo, load_commands
from emberswarm.simulate import run as simulate
from world.episode import final_arrays

from ..flags import BATCH, QUIET, SCENARIO, add_flags, flag


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, [flag("--algo", choices=ALGOS, default="heuristic"), flag("--episodes", type=int, default=1)],
              SCENARIO, [
                  flag("--policy", help="policy.safetensors for --algo rl/hg (default: models/madqn.safetensors for "
                                        "rl, models/hg-madqn.safetensors for hg)"),
                  flag("--lambda", dest="lam", type=float,
                       help="HG-MADQN fusion lambda (train.fusion_lambda); under a fusion.mode that reads no lambda "
                            "(score, gated) it flies Algorithm 1's coin at that lambda"),
                  flag("--out", required=True, help="results.json to write"),
                  flag("--save-state", help="final.npz of the last episode"),
                  flag("--commands", metavar="FILE.jsonl", help="ground-station commands to apply at their ticks: "
                                                                "the DIR/commands.jsonl of `emberswarm run`"),
                  BATCH, QUIET])


def run(args: argparse.Namespace) -> int:
    cfg = config_for_algo(config_mod.from_args(args), args.algo)
    if (note := config_mod.base_radius_note(cfg)) is not None:
        print(f"emberswarm sim: {note}", file=sys.stderr)
    policy = make_policy(args.algo, cfg, policy_path=args.policy)
    bar = tqdm(total=args.episodes * cfg.world.ticks, desc=f"sim {args.algo}", unit="tick", file=sys.stderr,
               disable=args.quiet)

    def on_tick(state, events) -> None:
        bar.update(1)
        if events.tick % 50 == 0:
            bar.set_postfix(burning=events.burning, burned=state.ignited_total)

    commands = None
    if args.commands:
        try:
            commands = load_commands(args.commands)
        except (OSError, ValueError) as err:
            raise SystemExit(f"emberswarm sim: --commands: {err}") from None
    results, final = simulate(cfg, args.algo, policy, args.episodes, cfg.world.seed, on_tick=on_tick,
                              commands=commands, batch=args.batch)
    bar.close()
    write_json(args.out, results)
    if args.save_state and final is not None:
        Path(args.save_state).parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(args.save_state, **final_arrays(final))
    s = results["summary"]
    print(json.dumps({"algo": args.algo, "episodes": args.episodes,
                      "burned_per_interval_mean": [round(v, 1) for v in s["burned_per_interval_mean"]],
                      "payload_per_interval_mean": [round(v, 1) for v in s["payload_per_interval_mean"]],
                      "success_rate": s["success_rate"], "ticks_per_s": round(results["timing"]["ticks_per_s"], 1),
                      "map_mode": results["map_mode"],
                      "link": {d: {k: v[k] for k in ("sent", "delivered", "dropped", "late")}
                               for d, v in results["link"].items()},
                      "out": str(args.out)}))
    return 0
