"""The `emberswarm` command line.  Flags, file names and JSON fields are a contract: keep them."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm import tqdm

from core import config as config_mod
from core.config import ALGOS, ConfigError
from core.seeds import SEED_SETS

from .atomic import write_json
from .sweep import DEFAULT_BATCH, EXECUTORS, Sweep, check_batch

SIM_ALGOS = ALGOS  # `sim --algo`: every policy, and none


def cmd_sim(args: argparse.Namespace) -> int:
    import numpy as np

    from agent.factory import make_policy
    from emberswarm.simulate import config_for_algo, run
    from world.episode import final_arrays

    cfg = config_for_algo(config_mod.from_args(args), args.algo)
    if (note := config_mod.base_radius_note(cfg)) is not None:
        print(f"emberswarm sim: {note}", file=sys.stderr)
    policy = make_policy(args.algo, cfg, policy_path=args.policy)
    total = args.episodes * cfg.world.ticks
    bar = tqdm(total=total, desc=f"sim {args.algo}", unit="tick", file=sys.stderr, disable=args.quiet)

    def on_tick(state, events) -> None:
        bar.update(1)
        if events.tick % 50 == 0:
            bar.set_postfix(burning=events.burning, burned=state.ignited_total)

    commands = None
    if args.commands:
        from emberswarm.simulate import load_commands

        try:
            commands = load_commands(args.commands)
        except (OSError, ValueError) as err:
            raise SystemExit(f"emberswarm sim: --commands: {err}") from None
    results, final = run(cfg, args.algo, policy, args.episodes, cfg.world.seed, on_tick=on_tick, commands=commands,
                         batch=args.batch)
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


def train_seed_job(job: tuple[config_mod.Config, str, str]) -> dict:
    """One training seed of `train --seeds` (a sweep's job): one torch thread, as every seed of the sweep and
    as the recipes in models/recipes ran side by side, so that the executor does not change the floats."""
    import torch

    from trainer.train import train

    cfg, out, device = job
    torch.set_num_threads(1)
    dqn = train(cfg, out, seed=cfg.world.seed, device=device, progress=False)
    return {"seed": cfg.world.seed, "out": out, "episodes": dqn.episode, "updates": dqn.updates}


def _train_sweep(cfg: config_mod.Config, args: argparse.Namespace) -> int:
    seeds = _csv(args.seeds, int, "--seeds")
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {args.seeds!r} must name distinct training seeds, e.g. 1,2,3")
    if args.seed is not None or args.resume:
        raise ConfigError("train --seeds trains fresh runs DIR/seedS: it takes neither --seed nor --resume")
    jobs = [(cfg.replace(world={"seed": s}), str(Path(args.out) / f"seed{s}"), args.device) for s in seeds]
    done = []
    bar = tqdm(total=len(jobs), desc=f"train seeds {args.seeds}", unit="seed", file=sys.stderr, disable=args.quiet)
    for result in _sweep(args).map(train_seed_job, jobs):
        done.append(result)
        bar.update(1)
    bar.close()
    print(json.dumps({"out": str(args.out), "executor": args.executor, "seeds": done}))
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    if args.batch is not None:
        check_batch(args.batch)
    train_overrides = {"episodes": args.episodes, "collect": args.collect, "collect_batch": args.batch}
    cfg = config_mod.from_args(args).replace(train={k: v for k, v in train_overrides.items() if v is not None})
    out = args.resume or args.out
    if out is None:
        print("emberswarm: error: train needs --out DIR (or --resume DIR)", file=sys.stderr)
        return 2
    if args.seeds is not None:
        return _train_sweep(cfg, args)  # torch is loaded by the sweep's jobs, not before their processes fork
    from trainer.train import train

    dqn = train(cfg, out, seed=cfg.world.seed, device=args.device, resume=args.resume is not None,
                progress=not args.quiet)
    print(json.dumps({"out": str(args.out or args.resume), "episodes": dqn.episode, "updates": dqn.updates}))
    return 0


def _csv(text: str, kind: type, flag: str) -> list:
    try:
        return [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"{flag} {text!r} must be a comma-separated list of {kind.__name__} values") from None


def cmd_experiment(args: argparse.Namespace) -> int:
    cfg = config_mod.from_args(args)
    if args.which == "comms" and args.replot:
        from .experiments.comms import report

        report(json.loads((Path(args.out) / "summary.json").read_text()), args.out)
        print(json.dumps({"out": str(args.out), "replotted": True}))
        return 0
    if args.which == "comms":
        from .experiments.comms import run_comms

        summary = run_comms(
            cfg, args.out, algos=_csv(args.algos, str, "--algos"), modes=_csv(args.modes, str, "--modes"),
            losses=_csv(args.loss, float, "--loss"), latencies=_csv(args.latency, int, "--latency"),
            episodes=args.episodes or 10, base_seed=cfg.world.seed, policy_path=args.policy, sweep=_sweep(args),
            progress=not args.quiet, command=["emberswarm", *sys.argv[1:]])
        print(json.dumps({"out": str(args.out), "cells": len(summary["cells"]),
                          "wall_s": round(summary["timing"]["wall_s"], 1)}))
        return 0
    if args.which == "online":
        from .experiments.online import run_online

        if args.config is None:
            raise ConfigError("experiment online needs --config FILE (the run and the trainer read the same scenario)")
        summary = run_online(cfg, args.config, args.out, missions=args.missions, seed=cfg.world.seed,
                             progress=not args.quiet)
        print(json.dumps({"out": str(args.out), "online": [round(r["eval_burned_rl"], 1) for r in summary["online"]]}))
        return 0
    if args.which == "ablation":
        from .experiments.ablation import run_ablation

        if args.policies is None:
            raise ConfigError("experiment ablation needs --policies DIR (hg_ours, obs_paper, reward_paper, paper_dqn)")
        summary = run_ablation(cfg, args.out, args.policies, episodes=args.episodes or 20, base_seed=cfg.world.seed,
                               sweep=_sweep(args), progress=not args.quiet, command=["emberswarm", *sys.argv[1:]])
        print(json.dumps({"out": str(args.out), "rows": {k: round(v["paired_mean"], 1)
                                                         for k, v in summary["rows"].items()}}))
        return 0
    if args.which == "link-train" and args.replot:
        from .experiments.link_train import tables

        summary = json.loads((Path(args.out) / "summary.json").read_text())
        (Path(args.out) / "tables.md").write_text(tables(summary))
        print(json.dumps({"out": str(args.out), "replotted": True}))
        return 0
    if args.which == "link-train":
        from .experiments.link_train import parse_arms, run_link_train

        if args.arms is None:
            raise ConfigError("experiment link-train needs --arms NAME=POLICY.safetensors,... (at least two)")
        summary = run_link_train(cfg, args.out, parse_arms(args.arms), episodes=args.episodes or 10,
                                 base_seed=cfg.world.seed, sweep=_sweep(args), progress=not args.quiet,
                                 command=["emberswarm", *sys.argv[1:]])
        print(json.dumps({"out": str(args.out), "burned_mean": {
            c: {a: round(v["burned_mean"], 1) for a, v in arms.items()} for c, arms in summary["conditions"].items()}}))
        return 0
    if args.which == "reward-terms":
        from .experiments.reward_terms import parse_arms as reward_arms
        from .experiments.reward_terms import run_reward_terms

        summary = run_reward_terms(cfg, args.out, reward_arms(args.arms or "heuristic"), episodes=args.episodes or 2,
                                   train_seed=cfg.world.seed, sweep=_sweep(args), progress=not args.quiet,
                                   command=["emberswarm", *sys.argv[1:]])
        print(json.dumps({"out": str(args.out), "return": {a: round(v["return_mean"], 2)
                                                           for a, v in summary["arms"].items()}}))
        return 0
    if args.which == "sensing":
        from .experiments.sensing import CALIBRATION_SEED, run_sensing

        summary = run_sensing(cfg, args.out, episodes=args.episodes or 4,
                              base_seed=CALIBRATION_SEED if args.seed is None else cfg.world.seed,
                              sweep=_sweep(args), progress=not args.quiet, command=["emberswarm", *sys.argv[1:]])
        print(json.dumps({"out": str(args.out), "chosen": summary["chosen"]}))
        return 0
    if args.which == "paper" and args.replot:
        from .experiments.paper import replot

        replot(args.out)
        print(json.dumps({"out": str(args.out), "replotted": True}))
        return 0
    from .experiments.paper import run_paper

    if args.policy and args.policies:
        raise ConfigError("experiment paper takes --policy FILE or --policies DIR (a recipe), not both")
    if args.rl_policy and args.rl_policies:
        raise ConfigError("experiment paper takes --rl-policy FILE or --rl-policies DIR (a recipe), not both")
    summary = run_paper(cfg, args.out, args.episodes or 20, cfg.world.seed, policy_path=args.policy or args.policies,
                        sweep=_sweep(args), progress=not args.quiet,
                        rl_policy_path=args.rl_policy or args.rl_policies, command=["emberswarm", *sys.argv[1:]],
                        seed_set_name=args.seed_set, only_arms=_csv(args.arms, str, "--arms") if args.arms else None)
    print(json.dumps({"out": str(args.out), "arms": {a: v["summary"]["success_rate"]
                                                      for a, v in summary["arms"].items()}}))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from emberswarm.bench import cmd_bench as run

    return run(args)


def cmd_config(args: argparse.Namespace) -> int:
    if args.doc:
        print(config_mod.reference_table(), end="")
    else:
        print(json.dumps(config_mod.from_args(args).to_dict(), indent=1))
    return 0


def _add_scenario_flags(p: argparse.ArgumentParser, defaults: bool = False) -> None:
    p.add_argument("--config", help="scenario TOML file (see docs/CONFIG.md)")
    p.add_argument("--ticks", type=int, help="ticks per episode (world.ticks)")
    p.add_argument("--drones", type=int, help="number of drones (drones.count)")
    p.add_argument("--grid", type=int, help="grid side (world.grid)")
    p.add_argument("--seed", type=int, help="base seed (world.seed)")
    p.add_argument("--link", metavar="SPEC",
                   help="link model and map mode, e.g. mode=gossip,loss=0.3,latency=5,up.loss=0.1 (the [link] "
                        "section; see docs/COMMS.md)")


def _add_sweep_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, help="parallel processes, or a local Ray's CPUs (default: all cores)")
    p.add_argument("--executor", choices=EXECUTORS, default="local",
                   help="where the jobs run: local processes, or Ray tasks (docs/DISTRIBUTED.md, Sweeps on a cluster)")
    p.add_argument("--ray-address", metavar="HOST:PORT",
                   help="--executor ray: the cluster to use (host:port, ray://host:port or auto); default: a local "
                        "Ray started for this call")


def _add_batch_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--batch", type=int, default=DEFAULT_BATCH,
                   help=f"episodes flown at once as one stack of worlds (default {DEFAULT_BATCH}); the results are "
                        "those of one by one, bit for bit")


def _sweep(args: argparse.Namespace) -> Sweep:
    batch = getattr(args, "batch", None)  # train's --batch is its collection's (None: the config's)
    return Sweep(args.executor, args.workers, args.ray_address, DEFAULT_BATCH if batch is None else batch)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="emberswarm", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("sim", help="in-process simulation of E episodes, all drones vectorised")
    p.add_argument("--algo", choices=SIM_ALGOS, default="heuristic")
    p.add_argument("--episodes", type=int, default=1)
    _add_scenario_flags(p)
    p.add_argument("--policy", help="policy.safetensors for --algo rl/hg (default: models/madqn.safetensors for "
                                    "rl, models/hg-madqn.safetensors for hg)")
    p.add_argument("--lambda", dest="lam", type=float, help="HG-MADQN fusion lambda (train.fusion_lambda); under a "
                   "fusion.mode that reads no lambda (score, gated) it flies Algorithm 1's coin at that lambda")
    p.add_argument("--out", required=True, help="results.json to write")
    p.add_argument("--save-state", help="final.npz of the last episode")
    p.add_argument("--commands", metavar="FILE.jsonl",
                   help="ground-station commands to apply at their ticks: the DIR/commands.jsonl of `emberswarm run`")
    _add_batch_flag(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("train", help="train the shared Q-network in-process (MADQN / HG-MADQN collection)")
    p.add_argument("--episodes", type=int, help="training episodes (train.episodes, default 50)")
    _add_scenario_flags(p)
    p.add_argument("--collect", choices=("hg", "rl"), help="hg = Algorithm 1 (default), rl = pure MADQN")
    p.add_argument("--device", default="cpu", help="cpu, cuda or auto")
    p.add_argument("--out", help="output folder: policy.safetensors, trainer.pt, train_log.csv, training_curve.png")
    p.add_argument("--resume", help="continue the run saved in this folder")
    p.add_argument("--seeds", metavar="S,S,...",
                   help="train these training seeds as one sweep, into --out DIR/seedS (one torch thread each)")
    _add_sweep_flags(p)
    p.add_argument("--batch", type=int, help="training episodes collected at once (train.collect_batch, default 1): "
                                             "B x drones transitions a tick for one round of updates")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("experiment", help="paper: the paper's evaluation protocol; comms: the link study; "
                                          "sensing: the seen footprint calibrated on Fig. 7; online: the distributed "
                                          "trainer's learning curve; link-train: policies trained under a link, "
                                          "flown under it; reward-terms: each policy's return split into the "
                                          "reward's terms, on training seeds")
    p.add_argument("which", choices=("paper", "comms", "sensing", "online", "ablation", "link-train", "reward-terms"))
    p.add_argument("--arms", help="link-train: NAME=POLICY.safetensors, NAME=DIR (a recipe's networks, as --policies "
                                  "reads them) or heuristic; the first is the reference "
                                  "(docs/COMMS.md, Training under the link); paper: only these arms of the protocol, "
                                  "e.g. hg,lambda_0.25,lambda_0.75 (the heuristic and Lévy always fly); "
                                  "reward-terms: heuristic, levy or NAME=POLICY.safetensors (flown as pure RL)")
    p.add_argument("--policies", help="ablation: folder of the trained networks (docs/RESULTS.md, Ablations); "
                                      "paper: a recipe's networks for the hg arms (DIR/*.safetensors or "
                                      "DIR/*/policy.safetensors)")
    p.add_argument("--rl-policies", help="paper: a recipe's networks for the rl arm (as --policies)")
    p.add_argument("--seed-set", choices=SEED_SETS, default="paper",
                   help="paper: the episode seeds (core.seeds): paper (episode_seed(--seed, k)), validation (every "
                        "choice is made on it) or test (the final numbers, once)")
    p.add_argument("--missions", type=int, default=6, help="online: consecutive `run --train` missions")
    p.add_argument("--episodes", type=int, help="episodes per arm / cell (default: paper 20, comms 10)")
    p.add_argument("--algos", default="heuristic,hg", help="comms: algorithms (heuristic, levy, rl, hg)")
    p.add_argument("--modes", default="shared,gossip,local", help="comms: map modes")
    p.add_argument("--loss", default="0,0.2,0.5,0.8", help="comms: loss probabilities (link.loss)")
    p.add_argument("--latency", default="0,10", help="comms: latencies in ticks (link.latency)")
    p.add_argument("--replot", action="store_true",
                   help="comms / paper / link-train: redraw figures and tables from DIR/summary.json")
    _add_scenario_flags(p)
    p.add_argument("--policy", help="policy.safetensors for hg (default: models/hg-madqn.safetensors); "
                                    "comms: for rl and hg")
    p.add_argument("--rl-policy", help="paper: policy.safetensors for the rl arm (default: models/madqn.safetensors)")
    _add_sweep_flags(p)
    _add_batch_flag(p)
    p.add_argument("--out", required=True)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_experiment)

    p = sub.add_parser("bench", help="benchmarks that print one JSON object")
    p.add_argument("what", choices=("world", "maps", "experiment", "protocol", "trainer", "record", "collect"))
    p.add_argument("--config")
    p.add_argument("--link", metavar="SPEC", help="maps: the link the drones' maps fly under (default loss=0.5)")
    p.add_argument("--against", metavar="REF",
                   help="experiment: the earlier commit to time `experiment paper` against (git ref; default HEAD~1); "
                        "collect: also time that commit's one-episode collection (default: none)")
    p.add_argument("--episodes", type=int, default=20, help="experiment: episodes per arm")
    p.add_argument("--workers", type=int, default=2, help="experiment: worker processes of each run")
    p.add_argument("--grid", type=int, help="grid side (default 300; experiment: the scenario's)")
    p.add_argument("--drones", type=int, help="drones (default 50; experiment: the scenario's)")
    p.add_argument("--ticks", type=int, help="ticks (default 300; experiment: the scenario's, the paper's 600)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--messages", type=int, default=100_000, help="record: small messages for the throughput run")
    p.add_argument("--loop-ticks", type=int, help="trainer: also time one training episode of this many ticks (one "
                                                  "update per tick) and report its cost per update against the bench's")
    p.add_argument("--no-zenoh", action="store_true", help="record: skip the over-Zenoh runs")
    p.add_argument("--lattice-forest", metavar="PATH",
                   help="world: also time rhaksar/simulators' LatticeForest (a checkout at PATH) in alternation "
                        "with the step, per burning-cell bin (--repeats episodes)")
    p.add_argument("--batch", metavar="B,B,...",
                   help="world: world-ticks per second of batches of B episodes (e.g. 1,4,16,64; the first is the "
                        "baseline), interleaved over --repeats rounds, with memory per world; collect: transitions "
                        "per second of train's collection of B episodes at once (default 1,4,16)")
    p.add_argument("--policy", help="world --batch: policy.safetensors for --algo rl/hg (default: the shipped model)")
    p.set_defaults(func=cmd_bench)

    from .cli_recording import add_recording_commands
    from .cli_swarm import add_swarm_commands

    add_swarm_commands(sub)
    add_recording_commands(sub)

    from .evaluate import add_parser as add_evaluate

    add_evaluate(sub, _add_scenario_flags, _add_sweep_flags, _add_batch_flag)

    p = sub.add_parser("config", help="print the resolved configuration (or --doc: the key reference)")
    _add_scenario_flags(p)
    p.add_argument("--doc", action="store_true")
    p.set_defaults(func=cmd_config)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.command_line = ["emberswarm", *(sys.argv[1:] if argv is None else argv)]  # provenance (evaluate)
    from .supervisor import die_with_parent

    die_with_parent()  # children of `emberswarm run` (recorder and viewer too) must not outlive it
    episodes = getattr(args, "episodes", None)
    if episodes is not None and episodes < 1:
        print(f"emberswarm: error: --episodes = {episodes} must be >= 1", file=sys.stderr)
        return 2
    try:
        return args.func(args)
    except ConfigError as err:
        print(f"emberswarm: config error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
