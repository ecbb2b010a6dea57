"""`emberswarm trainer`: the online DQN trainer, transitions in and weights out (nodes/trainer.py)."""

from __future__ import annotations

import argparse

from core import config as config_mod
from nodes.signals import stop_on_signals
from nodes.trainer import TrainerNode

from ..flags import NET, add_flags, flag


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, NET, [
        flag("--config", help="scenario TOML (train section), used when no world serves its config"),
        flag("--out", required=True, help="folder of trainer.pt (resumed when present), policy.safetensors"),
        flag("--init-policy", help="start from this policy.safetensors (fresh runs only)"),
        flag("--device", default="cpu"),
        flag("--threads", type=int, default=1, help="torch threads (0 = torch's default)"),
        flag("--checkpoint-s", type=float, default=30.0, help="seconds between checkpoints")])


def run(args: argparse.Namespace) -> int:
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    cfg = config_mod.load(args.config) if args.config else None
    srv = TrainerNode(args.out, cfg=cfg, mission=args.mission, mode=args.mode, connect=args.connect,
                      listen=args.listen, init_policy=args.init_policy, device=args.device,
                      checkpoint_s=args.checkpoint_s, lease_ms=args.lease_ms)
    with stop_on_signals(srv.stop_flag):
        return srv.run()
