"""`emberswarm train`: learn the shared Q-network in-process on the vectorised simulator.

CleanRL-style, top to bottom: every hyperparameter comes from ``cfg.train`` (emberswarm.config).
Experience is collected with Algorithm 1 (``train.collect = "hg"``: RL action with probability lambda,
heuristic otherwise, both kinds of transitions into the one shared buffer) or pure MADQN (``"rl"``).
Transitions of drones that the world flew home (return-to-base overrides the policy) are not stored,
since their action had no effect.  Episodes end by the tick limit, a truncation: ``done`` is False.
"""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agent.learned import FusionPolicy
from emberswarm.config import Config
from world.actions import MODE_RETURN
from world.counter_rng import STREAM_TRAINER, episode_seed, hash64
from world.sensing import observe
from world.state import init_state
from world.step import step

from .dqn import DQN, epsilon

LOG_FIELDS = ("episode", "return", "td_loss", "epsilon", "updates", "wall_s", "burned_total")


def training_seed(seed: int, episode: int) -> int:
    """Training episodes use their own seeds, disjoint in practice from the evaluation seeds of `sim`."""
    return episode_seed(int(hash64(seed, STREAM_TRAINER) >> np.uint64(1)), episode)


def run_training_episode(cfg: Config, dqn: DQN, policy: FusionPolicy, seed: int, bar: tqdm | None = None) -> dict:
    state = init_state(cfg, seed)
    obs = observe(state)
    feats = policy.features(obs)
    returns = np.zeros(state.n_drones)
    losses: list[float] = []
    for _ in range(cfg.world.ticks):
        acting = state.alive & (state.mode != MODE_RETURN)
        actions = policy.act(obs, seed)
        state, _ = step(state, actions, seed, inplace=True)
        next_obs = observe(state)
        next_feats = policy.features(next_obs)
        dqn.replay.add_batch(feats[acting], actions.move[acting], state.reward[acting], next_feats[acting], False)
        returns += state.reward
        for loss in dqn.train_tick():
            losses.append(loss)
            if dqn.updates % cfg.train.publish_every == 0:
                policy.qnet = dqn.numpy_policy()
        dqn.ticks += 1
        obs, feats = next_obs, next_feats
        if bar is not None:
            bar.update(1)
    return {"return": float(returns.mean()) if returns.size else 0.0,
            "td_loss": float(np.mean(losses)) if losses else float("nan"),
            "burned_total": state.ignited_total}


def plot_curve(log_path: Path, png_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(log_path.open()))
    ep = [int(r["episode"]) for r in rows]
    ret = [float(r["return"]) for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(ep, ret, marker="o", ms=3)
    ax.set_xlabel("episode")
    ax.set_ylabel("mean cumulative reward per drone")
    ax.set_title("MADQN training (cf. paper Fig. 3)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png_path, dpi=120)
    plt.close(fig)


def train(cfg: Config, out: str | Path, seed: int = 0, device: str = "cpu", resume: bool = False,
          progress: bool = True) -> DQN:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt, log_path = out / "trainer.pt", out / "train_log.csv"
    if resume:
        if not ckpt.exists():
            raise FileNotFoundError(f"--resume: {str(ckpt)!r} does not exist")
        dqn = DQN.resume(ckpt, cfg.train, device=device)
    else:
        dqn = DQN(cfg.train, seed=seed, device=device)
        with log_path.open("w", newline="") as f:
            csv.writer(f).writerow(LOG_FIELDS)
    lam = cfg.train.fusion_lambda if cfg.train.collect == "hg" else 1.0
    policy = FusionPolicy(cfg, dqn.numpy_policy(), lam, epsilon(dqn.episode, cfg.train))
    remaining = cfg.train.episodes - dqn.episode
    bar = tqdm(total=max(remaining, 0) * cfg.world.ticks, desc="train", unit="tick", file=sys.stderr,
               disable=not progress)
    for ep in range(dqn.episode, cfg.train.episodes):
        start = time.perf_counter()
        updates_before = dqn.updates
        policy.epsilon = epsilon(ep, cfg.train)
        stats = run_training_episode(cfg, dqn, policy, training_seed(dqn.seed, ep), bar)
        wall = time.perf_counter() - start
        dqn.episode = ep + 1
        row = {"episode": ep, "return": round(stats["return"], 4), "td_loss": round(stats["td_loss"], 6),
               "epsilon": round(policy.epsilon, 5), "updates": dqn.updates, "wall_s": round(wall, 2),
               "burned_total": stats["burned_total"]}
        with log_path.open("a", newline="") as f:
            csv.DictWriter(f, LOG_FIELDS).writerow(row)
        bar.set_postfix(ep=ep, ret=row["return"], loss=row["td_loss"], eps=row["epsilon"],
                        ups=round((dqn.updates - updates_before) / max(wall, 1e-9), 1))
        dqn.save_policy(out / "policy.safetensors")
        dqn.checkpoint(ckpt)
    bar.close()
    if log_path.exists():
        plot_curve(log_path, out / "training_curve.png")
    return dqn
