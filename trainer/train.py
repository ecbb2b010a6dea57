"""`emberswarm train`: learn the shared Q-network in-process on the vectorised simulator.

CleanRL-style, top to bottom: every hyperparameter comes from ``cfg.train`` (core.config).
Experience is collected with Algorithm 1 (``train.collect = "hg"``: RL action with probability lambda,
heuristic otherwise, both kinds of transitions into the one shared buffer) or pure MADQN (``"rl"``).
Transitions of drones that the world flew home (return-to-base overrides the policy) are not stored,
since their action had no effect.  Episodes end by the tick limit, a truncation: ``done`` is False.
``train.collect_batch`` = B > 1 collects B episodes at once on one batch of worlds (``run_training_batch``,
CleanRL's num_envs): B times the transitions a tick for the same update cadence.

Every ``train.eval_every`` episodes (and after the last) the greedy network (epsilon 0) is evaluated on
``train.eval_episodes`` fixed seeds of their own stream, disjoint from the training seeds and from the
seeds of `sim` / `experiment paper`: as the lambda fusion (``eval_burned_hg``), as pure RL
(``eval_burned_rl``) and, for reference, the heuristic on the same seeds (``eval_burned_heuristic``).

Every tick runs on world.engine, the tick engine of `sim` and the world server, under the scenario's
``[link]`` (``--link``; by default the paper's perfect shared map): training and evaluation episodes read
the pheromone their map mode and link deliver, and each episode's link statistics go to train_log.csv
(``link_<direction>_sent / _delivered / _late``).
"""

from __future__ import annotations

import csv
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agent.experience import TransitionBuilder
from agent.heuristic import HeuristicPolicy
from agent.learned import FusionPolicy
from agent.policy import Policy
from agent.qnetwork import NumpyQNetwork
from comms.link import DIRECTIONS
from core.config import Config
from core.observation import OBS_DIMS
from core.seeds import BC_OFFSET_CHECKED, validation_seeds
from core.seeds import unreserved_training_seed as training_seed  # the seed of training episode k of a run
from core.threads import one_blas_thread
from world.engine import BatchEngine
from world.episode import run_batch, run_episode

from .dqn import DQN, epsilon
from .host import host_record

LINK_STATS = ("sent", "delivered", "late")  # of each link direction, per episode in train_log.csv
LINK_FIELDS = tuple(f"link_{d}_{k}" for d in DIRECTIONS for k in LINK_STATS)
LOG_FIELDS = ("episode", "return", "td_loss", "epsilon", "updates", "wall_s", "burned_total", "q_mean",
              "eval_burned_hg", "eval_burned_rl", "eval_burned_heuristic", *LINK_FIELDS,
              "eval_s")  # eval_s: the seconds of wall_s that the episode's evaluation took (0 without one)


BC_EPISODE_OFFSET = BC_OFFSET_CHECKED  # the pre-training rollouts fly training episodes 1e6, 1e6 + 1, ... of the seed


def evaluation_seeds(count: int) -> list[int]:
    """The learning curve's seeds: the first ``count`` of the validation set (core.seeds), the same for every
    training seed, so runs compare."""
    return validation_seeds(count)


def _learn_tick(cfg: Config, dqn: DQN, policy: FusionPolicy, feats: np.ndarray, margin: float, learn: bool,
                losses: list[float], q_means: list[float]) -> None:
    """The update cadence after a tick of collection: the updates due, the acting network refreshed every
    ``publish_every`` of them (its mean Q on this tick's features logged), the tick counted."""
    if learn and dqn.due(dqn.ticks):
        for loss in dqn.train_tick(margin):
            losses.append(loss)
            if dqn.updates % cfg.train.publish_every == 0:
                policy.qnet = dqn.numpy_policy()
                q_means.append(dqn.q_mean(feats))
    dqn.ticks += int(learn)


def collection_policy(cfg: Config, dqn: DQN, eps: float) -> FusionPolicy:
    """The policy that collects the training episodes: the fusion of the network being trained at ``eps``
    (train.collect: hg at train.fusion_lambda, rl at lambda 1), the heuristic's move kept as the margin loss's
    label, and no network rows for the drones whose move the world decides, which no transition keeps."""
    tc = cfg.train
    lam = tc.fusion_lambda if tc.collect == "hg" else 1.0
    return FusionPolicy(cfg, dqn.numpy_policy(), lam, eps, keep_heuristic_move=tc.margin > 0, world_moves_unused=True)


def run_training_episode(cfg: Config, dqn: DQN, policy: FusionPolicy, seed: int, bar: tqdm | None = None,
                         margin: float = 0.0, learn: bool = True) -> dict:
    """One training episode: :func:`run_training_batch` of one seed."""
    return run_training_batch(cfg, dqn, policy, [seed], bar, margin, learn)[0]


def run_training_batch(cfg: Config, dqn: DQN, policy: FusionPolicy, seeds: list[int], bar: tqdm | None = None,
                       margin: float = 0.0, learn: bool = True) -> list[dict]:
    """Training episodes on the tick engine, under the scenario's link (a perfect one by default): one batch of
    worlds (world.engine.BatchEngine, ``train.collect_batch`` of them) acted on in one call a tick; each episode's
    transitions go to the buffer, episode by episode, and the update cadence runs once a tick.

    With ``margin`` > 0 every stored transition carries the heuristic's move as its label and each update
    adds ``margin`` times DQfD's large-margin loss.  With ``learn = False`` the episodes only collect
    (labelled) transitions: no update, and the update cadence's tick counter stays.  Returns each episode's
    statistics (td_loss and q_mean are the batch's)."""
    label = margin > 0 or not learn
    engine = BatchEngine(cfg, seeds)
    nd = engine.worlds.n_drones
    row_seeds = np.repeat(engine.seeds, nd)
    # One builder for the whole batch, each drone known by its row (world b's drones are rows b * nd ...): it
    # closes a tick's transitions in row order, world by world, as B builders of one world each would.
    row_ids = np.arange(len(seeds) * nd, dtype=np.int64)
    obs = engine.observe()
    feats = policy.features(obs, row_seeds)
    returns = np.zeros((len(seeds), nd))
    losses: list[float] = []
    q_means: list[float] = []
    experience = TransitionBuilder()
    taken: list = []

    def act(o, s):
        taken[:] = [policy.act(o, s)]
        return taken[0]

    for _ in range(cfg.world.ticks):
        engine.tick(act, obs=obs)
        move, expert = taken[0].move, policy.heuristic_move if label else None
        next_obs = engine.observe()
        next_feats = policy.features(next_obs, row_seeds)
        experience.open(replace(obs, drone_id=row_ids), feats, move, expert)
        t = experience.close(replace(next_obs, drone_id=row_ids), next_feats)
        dqn.replay.add_batch(t.obs, t.action, t.reward, t.next_obs, False, t.expert)
        returns += engine.worlds.reward  # (B, nd): each world's drones' rewards of this tick
        _learn_tick(cfg, dqn, policy, feats, margin, learn, losses, q_means)
        obs, feats = next_obs, next_feats
        if bar is not None:
            bar.update(len(seeds))
    return [{"return": float(returns[b].mean()) if nd else 0.0,
             "td_loss": float(np.mean(losses)) if losses else float("nan"),
             "q_mean": float(np.mean(q_means)) if q_means else float("nan"),
             "burned_total": engine.sims[b].world.ignited_total, "link": engine.sims[b].link.finish()}
            for b in range(len(seeds))]


def pretrain_on_heuristic(cfg: Config, dqn: DQN, progress: bool = True) -> dict:
    """``train.init = "heuristic"``: DQfD's pre-training (Hester et al. 2018) before the first DQN episode.

    ``bc_episodes`` heuristic rollouts on training seeds of their own (episodes BC_EPISODE_OFFSET + k) fill the
    replay buffer, each transition labelled with the heuristic's move (the one taken); then ``bc_updates``
    updates of the TD loss plus ``bc_margin`` times the large-margin loss clone the heuristic's moves while
    Q learns their returns.  The transitions stay in the buffer, as DQfD keeps its demonstrations."""
    tc = cfg.train
    heuristic = FusionPolicy(cfg, dqn.numpy_policy(), 0.0, 0.0)  # lambda 0: the heuristic, labelling its moves
    start = time.perf_counter()
    bar = tqdm(total=tc.bc_episodes * cfg.world.ticks + tc.bc_updates, desc="pretrain (heuristic)", unit="step",
               file=sys.stderr, disable=not progress)
    for k in range(tc.bc_episodes):
        run_training_episode(cfg, dqn, heuristic, training_seed(dqn.seed, BC_EPISODE_OFFSET + k), bar, learn=False)
    losses = []
    for _ in range(tc.bc_updates):
        losses.append(dqn.update(dqn.replay.sample(tc.batch), tc.bc_margin))
        bar.update(1)
    bar.close()
    sample = dqn.replay.sample(min(len(dqn.replay), 20_000))
    agree = float(np.mean(dqn.numpy_policy().greedy(sample.obs) == sample.expert))
    return {"bc_episodes": tc.bc_episodes, "transitions": len(dqn.replay), "bc_updates": tc.bc_updates,
            "loss_last_100": float(np.mean(losses[-100:])) if losses else float("nan"),
            "agreement_with_heuristic_replay": round(agree, 4), "wall_s": round(time.perf_counter() - start, 2)}


def burned(cfg: Config, policy: Policy, seed: int) -> int:
    """Cells burned in one episode flown by ``policy``, under the scenario's link (by default the perfect
    shared map of the paper)."""
    return run_episode(cfg, policy, seed).final.ignited_total


def link_columns(link: dict) -> dict[str, int]:
    """The train_log.csv columns of one episode's link statistics (results.json's ``link`` object)."""
    return {f"link_{d}_{k}": int(link[d][k]) for d in DIRECTIONS for k in LINK_STATS}


def evaluate(cfg: Config, qnet: NumpyQNetwork, seeds: list[int]) -> dict[str, float]:
    """Mean burned cells of the greedy network (epsilon 0) as the lambda fusion and as pure RL."""
    hg = FusionPolicy(cfg, qnet, cfg.train.fusion_lambda, 0.0, name="hg")
    rl = FusionPolicy(cfg, qnet, 1.0, 0.0, name="rl")
    return {"eval_burned_hg": mean_burned(cfg, hg, seeds), "eval_burned_rl": mean_burned(cfg, rl, seeds)}


def mean_burned(cfg: Config, policy: Policy, seeds: list[int]) -> float:
    """Mean of :func:`burned` over ``seeds``, the episodes flown as one batch (world.episode.run_batch: the
    same episodes as one by one)."""
    return float(np.mean([ep.final.ignited_total for ep in run_batch(cfg, policy, seeds)]))


def keep_if_best(dqn: DQN, out: Path, meta: dict, eval_hg: float) -> None:
    """Early stopping on the learning curve: the network of the lowest ``eval_burned_hg`` so far (the earliest
    of equals) goes to ``best_policy.safetensors``, its episode and score to ``best.json``.  The learning
    curve flies validation seeds, so this is a choice made on validation, never on test."""
    if eval_hg >= dqn.extra.get("best_eval_burned_hg", float("inf")):
        return
    dqn.extra["best_eval_burned_hg"] = eval_hg
    dqn.save_policy(out / "best_policy.safetensors", meta)
    (out / "best.json").write_text(json.dumps({"episode": dqn.episode - 1, "updates": dqn.updates,
                                               "eval_burned_hg": eval_hg}, indent=1))


def _log_header(log_path: Path) -> list[str]:
    """The columns of an existing train_log.csv: a run resumed from a log written before a column was added
    goes on in its own columns."""
    with log_path.open(newline="") as f:
        return next(csv.reader(f), list(LOG_FIELDS))


def plot_curve(log_path: Path, png_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(log_path.open()))
    ep = [int(r["episode"]) for r in rows]
    ret = [float(r["return"]) for r in rows]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 3.8))
    ax.plot(ep, ret, marker="o", ms=3)
    ax.set_xlabel("episode")
    ax.set_ylabel("mean cumulative reward per drone")
    ax.set_title("Training reward (cf. paper Fig. 3)")
    ax.grid(alpha=0.3)
    evals = [r for r in rows if r.get("eval_burned_hg")]
    for key, label in (("eval_burned_hg", "HG-MADQN (greedy)"), ("eval_burned_rl", "RL (greedy)"),
                       ("eval_burned_heuristic", "heuristic")):
        if evals:
            bx.plot([int(r["episode"]) for r in evals], [float(r[key]) for r in evals], marker="o", ms=4,
                    label=label, ls="--" if key.endswith("heuristic") else "-")
    bx.set_xlabel("episode")
    bx.set_ylabel("mean burned cells, evaluation seeds")
    bx.set_title("Greedy evaluation (seeds disjoint from training)")
    bx.grid(alpha=0.3)
    if evals:
        bx.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png_path, dpi=120)
    plt.close(fig)


def train(cfg: Config, out: str | Path, seed: int = 0, device: str = "cpu", resume: bool = False,
          progress: bool = True) -> DQN:
    """The training loop (module docstring).  numpy runs one BLAS thread meanwhile: its idle threads spin
    between the small products of acting and take the cores from torch's update (core.threads)."""
    with one_blas_thread():
        return _train(cfg, out, seed, device, resume, progress)


def _train(cfg: Config, out: str | Path, seed: int, device: str, resume: bool, progress: bool) -> DQN:
    tc = cfg.train
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt, log_path = out / "trainer.pt", out / "train_log.csv"
    if resume:
        if not ckpt.exists():
            raise FileNotFoundError(f"--resume: {str(ckpt)!r} does not exist")
        dqn = DQN.resume(ckpt, tc, device=device)
    else:
        dqn = DQN(tc, seed=seed, device=device, obs_dim=OBS_DIMS[cfg.observation.kind],
                  policy=cfg.policy)
        with log_path.open("w", newline="") as f:
            csv.writer(f).writerow(LOG_FIELDS)
    if tc.init == "heuristic" and "pretrain" not in dqn.extra:
        dqn.extra["pretrain"] = pretrain_on_heuristic(cfg, dqn, progress)
        (out / "pretrain.json").write_text(json.dumps(dqn.extra["pretrain"], indent=1))
    policy = collection_policy(cfg, dqn, epsilon(dqn.episode, tc))
    seeds = evaluation_seeds(tc.eval_episodes)
    if "eval_burned_heuristic" not in dqn.extra:  # the heuristic does not learn: evaluate it once
        dqn.extra["eval_burned_heuristic"] = mean_burned(cfg, HeuristicPolicy(cfg), seeds) if seeds else float("nan")
    header = _log_header(log_path)
    remaining = tc.episodes - dqn.episode
    bar = tqdm(total=max(remaining, 0) * cfg.world.ticks, desc="train", unit="tick", file=sys.stderr,
               disable=not progress)
    meta = {"collect": tc.collect, "observation_kind": cfg.observation.kind, "reward_kind": cfg.reward.kind,
            "init": tc.init, "margin": tc.margin, "precision": dqn.precision}
    (out / "host.json").write_text(json.dumps(host_record(tc.precision, dqn.device), indent=1) + "\n")
    for first in range(dqn.episode, tc.episodes, tc.collect_batch):
        start = time.perf_counter()
        updates_before = dqn.updates
        batch = list(range(first, min(first + tc.collect_batch, tc.episodes)))
        policy.epsilon = epsilon(first, tc)  # a batch's episodes share the schedule's value of its first
        stats = run_training_batch(cfg, dqn, policy, [training_seed(dqn.seed, ep) for ep in batch], bar,
                                   margin=tc.margin * tc.margin_decay ** first)
        wall = (time.perf_counter() - start) / len(batch)
        for ep, st in zip(batch, stats, strict=True):
            dqn.episode = ep + 1
            row = {"episode": ep, "return": round(st["return"], 4), "td_loss": round(st["td_loss"], 6),
                   "epsilon": round(policy.epsilon, 5), "updates": dqn.updates, "wall_s": 0.0,
                   "burned_total": st["burned_total"], "q_mean": round(st["q_mean"], 4),
                   "eval_burned_hg": "", "eval_burned_rl": "", "eval_burned_heuristic": "",
                   **link_columns(st["link"]), "eval_s": 0.0}
            if seeds and ((ep + 1) % tc.eval_every == 0 or ep + 1 == tc.episodes):
                eval_start = time.perf_counter()
                row.update({k: round(v, 2) for k, v in evaluate(cfg, dqn.numpy_policy(), seeds).items()})
                row["eval_burned_heuristic"] = round(dqn.extra["eval_burned_heuristic"], 2)
                keep_if_best(dqn, out, meta, row["eval_burned_hg"])
                row["eval_s"] = round(time.perf_counter() - eval_start, 2)
            row["wall_s"] = round(wall + row["eval_s"], 2)
            with log_path.open("a", newline="") as f:
                csv.DictWriter(f, header, extrasaction="ignore").writerow(row)
        bar.set_postfix(ep=batch[-1], ret=row["return"], loss=row["td_loss"], eps=row["epsilon"],
                        hg=row["eval_burned_hg"], ups=round((dqn.updates - updates_before) / max(wall, 1e-9), 1))
        dqn.save_policy(out / "policy.safetensors", meta)
        dqn.checkpoint(ckpt)
    bar.close()
    if log_path.exists():
        plot_curve(log_path, out / "training_curve.png")
    return dqn
