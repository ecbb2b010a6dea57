"""`emberswarm train`: the shared Q-network trained in-process, one run or a sweep of training seeds."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm import tqdm

from core import config as config_mod
from core.config import ConfigError
from emberswarm.sweep import check_batch

from ..flags import QUIET, SCENARIO, SWEEP, add_flags, csv_list, flag, sweep_of


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, [flag("--episodes", type=int, help="training episodes (train.episodes, default 50)")], SCENARIO, [
        flag("--collect", choices=("hg", "rl"), help="hg = Algorithm 1 (default), rl = pure MADQN"),
        flag("--device", default="cpu", help="cpu, cuda or auto"),
        flag("--out", help="output folder: policy.safetensors, trainer.pt, train_log.csv, training_curve.png"),
        flag("--resume", help="continue the run saved in this folder"),
        flag("--seeds", metavar="S,S,...",
             help="train these training seeds as one sweep, into --out DIR/seedS (one torch thread each)"),
    ], SWEEP, [
        flag("--batch", type=int, help="training episodes collected at once (train.collect_batch, default 1): "
                                       "B x drones transitions a tick for one round of updates"),
        QUIET])


def seed_job(job: tuple[config_mod.Config, str, str]) -> dict:
    """One training seed of `train --seeds` (a sweep's job): one torch thread, as every seed of the sweep and
    as the recipes in models/recipes ran side by side, so that the executor does not change the floats."""
    import torch  # in the job's process: the sweep's processes fork before torch loads

    from trainer.train import train

    cfg, out, device = job
    torch.set_num_threads(1)
    dqn = train(cfg, out, seed=cfg.world.seed, device=device, progress=False)
    return {"seed": cfg.world.seed, "out": out, "episodes": dqn.episode, "updates": dqn.updates}


def _train_sweep(cfg: config_mod.Config, args: argparse.Namespace) -> int:
    seeds = csv_list(args.seeds, int, "--seeds")
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {args.seeds!r} must name distinct training seeds, e.g. 1,2,3")
    if args.seed is not None or args.resume:
        raise ConfigError("train --seeds trains fresh runs DIR/seedS: it takes neither --seed nor --resume")
    jobs = [(cfg.replace(world={"seed": s}), str(Path(args.out) / f"seed{s}"), args.device) for s in seeds]
    done = []
    bar = tqdm(total=len(jobs), desc=f"train seeds {args.seeds}", unit="seed", file=sys.stderr, disable=args.quiet)
    for result in sweep_of(args).map(seed_job, jobs):
        done.append(result)
        bar.update(1)
    bar.close()
    print(json.dumps({"out": str(args.out), "executor": args.executor, "seeds": done}))
    return 0


def run(args: argparse.Namespace) -> int:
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
