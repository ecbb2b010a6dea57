"""`emberswarm experiment online`: the distributed trainer learns, measured like `train`.

Consecutive `emberswarm run --train` missions share one trainer folder: the trainer process (fed only by
the transitions the drone processes stream over Zenoh) resumes from its checkpoint each mission, and the
agents start each mission from the weights the last one ended with.  Mission 0 starts from random
weights.  Before the first mission and after each one, the trainer's policy is evaluated greedily exactly
as `train` evaluates (trainer.train.evaluate, the same evaluation seeds).  For comparison the in-process
`train` runs as many episodes of the same scenario, evaluated after every episode; both curves are drawn
over the transitions each learner had received.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

from tqdm import tqdm

from agent.heuristic import HeuristicPolicy
from agent.qnetwork import NumpyQNetwork
from core.config import Config, ConfigError
from core.observation import OBS_DIMS

from ..flags import flag

ONLINE_FIELDS = ("mission", "transitions", "updates", "eval_burned_hg", "eval_burned_rl", "eval_burned_heuristic")
MISSION_SEED = 5_000_000  # mission k flies --seed MISSION_SEED + k (its episode 0): not an evaluation seed


def run_online(cfg: Config, config_path: str, out: str | Path, missions: int, drones_per_process: int = 2,
               seed: int = 0, progress: bool = True) -> dict:
    # torch only when the experiment runs: the experiment parser imports this module for its flags
    from trainer.dqn import DQN
    from trainer.train import burned, evaluate, evaluation_seeds, train

    out = Path(out)
    live = out / "online"
    live.mkdir(parents=True, exist_ok=True)
    seeds = evaluation_seeds(cfg.train.eval_episodes)
    heuristic = sum(burned(cfg, HeuristicPolicy(cfg), s) for s in seeds) / max(len(seeds), 1)
    init = live / "init.safetensors"
    DQN(cfg.train, seed=seed, obs_dim=OBS_DIMS[cfg.observation.kind], policy=cfg.policy).save_policy(
        init, {"collect": cfg.train.collect})
    rows = [{"mission": -1, "transitions": 0, "updates": 0, **evaluate(cfg, NumpyQNetwork.load(init), seeds),
             "eval_burned_heuristic": heuristic}]
    log_path = out / "online_log.csv"
    bar = tqdm(total=missions, desc="online missions", unit="mission", file=sys.stderr, disable=not progress)
    for k in range(missions):
        policy = init if k == 0 else live / "policy.safetensors"
        cmd = [sys.executable, "-m", "emberswarm.cli", "run", "--config", config_path, "--algo", cfg.train.collect,
               "--train", "--policy", str(policy), "--seed", str(MISSION_SEED + k), "--drones", str(cfg.drones.count),
               "--grid", str(cfg.world.grid), "--ticks", str(cfg.world.ticks), "--drones-per-process",
               str(drones_per_process), "--no-record", "--quiet", "--out", str(live)]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
        if done.returncode != 0:
            raise RuntimeError(f"mission {k} failed ({done.returncode}): {done.stderr[-2000:]}")
        (out / f"mission_{k}.json").write_text((live / "summary.json").read_text())
        status = json.loads((live / "trainer_status.json").read_text())
        qnet = NumpyQNetwork.load(live / "policy.safetensors")
        rows.append({"mission": k, "transitions": status["received"], "updates": status["updates"],
                     **evaluate(cfg, qnet, seeds), "eval_burned_heuristic": heuristic})
        bar.update(1)
        bar.set_postfix(rl=rows[-1]["eval_burned_rl"], hg=rows[-1]["eval_burned_hg"])
    bar.close()
    with log_path.open("w", newline="") as f:
        w = csv.DictWriter(f, ONLINE_FIELDS)
        w.writeheader()
        w.writerows(rows)
    # the in-process loop on the same scenario, one evaluation per episode
    local = cfg.replace(train={"episodes": missions, "eval_every": 1})
    train(local, out / "inprocess", seed=seed, progress=progress)
    summary = {"command": ["emberswarm", *sys.argv[1:]], "missions": missions, "online": rows,
               "inprocess": list(csv.DictReader((out / "inprocess" / "train_log.csv").open())),
               "transitions_per_episode": cfg.drones.count * cfg.world.ticks, "config": cfg.to_dict()}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    plot(summary, out / "online_vs_inprocess.png")
    return summary


def plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    per_ep = summary["transitions_per_episode"]
    fig, ax = plt.subplots(figsize=(7, 4))
    for key, label in (("eval_burned_rl", "RL"), ("eval_burned_hg", "HG-MADQN")):
        ax.plot([r["transitions"] for r in summary["online"]], [float(r[key]) for r in summary["online"]],
                marker="o", label=f"{label}, online trainer (Zenoh)")
        start = float(summary["online"][0][key])  # both learners start from the same random weights
        ax.plot([0] + [(int(r["episode"]) + 1) * per_ep for r in summary["inprocess"]],
                [start] + [float(r[key]) for r in summary["inprocess"]], marker="s", ls="--",
                label=f"{label}, in-process train")
    ax.axhline(float(summary["online"][0]["eval_burned_heuristic"]), c="gray", ls=":", label="heuristic")
    ax.set_xlabel("transitions received (in-process: drones x ticks per episode, an upper bound)")
    ax.set_ylabel("mean burned cells, greedy evaluation")
    ax.set_title("Online trainer vs in-process train (same evaluation)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (flag("--missions", type=int, default=6, help="consecutive `run --train` missions"),)


def command(cfg: Config, args) -> dict:
    """`emberswarm experiment online`: the distributed trainer's learning curve, and the line it prints."""
    if args.config is None:
        raise ConfigError("experiment online needs --config FILE (the run and the trainer read the same scenario)")
    summary = run_online(cfg, args.config, args.out, missions=args.missions, seed=cfg.world.seed,
                         progress=not args.quiet)
    return {"out": str(args.out), "online": [round(r["eval_burned_rl"], 1) for r in summary["online"]]}
