"""Training's collection in batches (train.collect_batch, `train --batch`): a batch of episodes collects what
each collects alone, and the loop logs, evaluates and checkpoints every episode of a batch."""

import csv
import json

import numpy as np

from agent.learned import FusionPolicy
from core.config import Config
from emberswarm.cli import main
from trainer.dqn import DQN
from trainer.train import collection_policy, run_training_batch, run_training_episode, train

SMALL = Config().replace(
    world={"grid": 40, "ticks": 40}, drones={"count": 6, "base_radius": 3.0, "base_x": 4, "base_y": 4},
    train={"hidden": [16], "batch": 32, "learning_starts": 64, "target_sync": 50, "episodes": 5, "eval_every": 2,
           "eval_episodes": 1, "publish_every": 10})
SEEDS = [5, 9, 14]


def _rows(dqn: DQN) -> np.ndarray:
    """The replay buffer's transitions as sorted rows (obs, action, reward, next_obs, expert)."""
    st = dqn.replay.state_dict()
    rows = np.concatenate([st["obs"], st["action"][:, None], st["reward"][:, None], st["next_obs"],
                           st["expert"][:, None]], axis=1).astype(np.float64)
    return rows[np.lexsort(rows.T[::-1])]


def test_a_batch_collects_the_transitions_of_its_episodes_alone():
    """Collection without learning (the pre-training rollouts' mode): the policy does not change within the batch,
    so the buffer holds exactly the transitions of the episodes flown one by one, labels included."""
    def collected(batched: bool) -> tuple[np.ndarray, list[int]]:
        dqn = DQN(SMALL.train, seed=3)
        policy = FusionPolicy(SMALL, dqn.numpy_policy(), 0.5, 0.1, keep_heuristic_move=True)
        if batched:
            stats = run_training_batch(SMALL, dqn, policy, SEEDS, learn=False)
        else:
            stats = [run_training_episode(SMALL, dqn, policy, s, learn=False) for s in SEEDS]
        return _rows(dqn), [s["burned_total"] for s in stats]

    (alone, burned_alone), (batch, burned_batch) = collected(False), collected(True)
    assert burned_batch == burned_alone and len(set(burned_alone)) > 1
    assert alone.shape == batch.shape and alone.shape[0] > 3 * 30 * 6 // 2
    np.testing.assert_array_equal(batch, alone)


def test_a_batch_stores_each_ticks_transitions_world_by_world():
    """The replay buffer's order (what its sampling indexes): each tick's transitions world by world, each
    world's drone by drone, as one transition builder per world filled it (the reference kept here)."""
    from agent.experience import TransitionBuilder
    from world.engine import BatchEngine

    def reference() -> DQN:
        dqn = DQN(SMALL.train, seed=3)
        policy = FusionPolicy(SMALL, dqn.numpy_policy(), 0.5, 0.1, keep_heuristic_move=True)
        engine = BatchEngine(SMALL, SEEDS)
        nd = engine.worlds.n_drones
        row_seeds = np.repeat(engine.seeds, nd)
        builders = [TransitionBuilder() for _ in SEEDS]
        obs = engine.observe()
        feats = policy.features(obs, row_seeds)
        taken = []
        for _ in range(SMALL.world.ticks):
            engine.tick(lambda o, s: taken.append(policy.act(o, s)) or taken[-1], obs=obs)
            next_obs = engine.observe()
            next_feats = policy.features(next_obs, row_seeds)
            for b, builder in enumerate(builders):
                rows = slice(b * nd, (b + 1) * nd)
                builder.open(obs.rows(rows), feats[rows], taken[-1].move[rows], policy.heuristic_move[rows])
                t = builder.close(next_obs.rows(rows), next_feats[rows])
                dqn.replay.add_batch(t.obs, t.action, t.reward, t.next_obs, False, t.expert)
            obs, feats = next_obs, next_feats
        return dqn

    dqn = DQN(SMALL.train, seed=3)
    policy = FusionPolicy(SMALL, dqn.numpy_policy(), 0.5, 0.1, keep_heuristic_move=True)
    run_training_batch(SMALL, dqn, policy, SEEDS, learn=False)
    ref = reference()
    assert dqn.replay.size == ref.replay.size > 0
    for name in ("obs", "action", "reward", "next_obs", "expert"):
        np.testing.assert_array_equal(getattr(dqn.replay, name), getattr(ref.replay, name), err_msg=name)


def test_training_in_batches_logs_evaluates_and_saves_every_episode(tmp_path):
    cfg = SMALL.replace(train={"collect_batch": 2})
    dqn = train(cfg, tmp_path, seed=1, progress=False)
    rows = list(csv.DictReader((tmp_path / "train_log.csv").open()))
    assert [int(r["episode"]) for r in rows] == [0, 1, 2, 3, 4] and dqn.episode == 5
    # batches {0, 1}, {2, 3}, {4}: one update round a tick of a batch, so the pairs share their update count
    assert rows[0]["updates"] == rows[1]["updates"] and rows[2]["updates"] == rows[3]["updates"]
    assert int(rows[4]["updates"]) > int(rows[3]["updates"]) > int(rows[1]["updates"]) > 0
    assert [bool(r["eval_burned_hg"]) for r in rows] == [False, True, False, True, True]  # eval_every 2, and last
    assert (tmp_path / "policy.safetensors").exists() and (tmp_path / "trainer.pt").exists()
    assert json.loads((tmp_path / "best.json").read_text())["episode"] in (1, 3, 4)


def test_train_batch_flag_names_a_bad_value(tmp_path, capsys):
    assert main(["train", "--batch", "0", "--out", str(tmp_path / "x")]) == 2
    assert "--batch 0 must be at least 1" in capsys.readouterr().err


def test_the_collection_runs_no_network_rows_for_moves_the_world_decides():
    """train's collection policy (collection_policy) leaves out the network rows of drones returning to base
    (here their battery sends them home within the episode): the same replay buffer, bit for bit, and the
    network ran on fewer rows."""
    cfg = SMALL.replace(drones={"move_cost": 0.03})

    def collected(world_moves_unused: bool) -> tuple[DQN, int]:
        dqn = DQN(cfg.train, seed=3)
        policy = FusionPolicy(cfg, dqn.numpy_policy(), 0.5, 0.1, keep_heuristic_move=True,
                              world_moves_unused=world_moves_unused)
        run_training_batch(cfg, dqn, policy, SEEDS, learn=False)
        return dqn, policy.qnet.rows_evaluated

    (full, rows_full), (lean, rows_lean) = collected(False), collected(True)
    assert 0 < rows_lean < rows_full
    assert lean.replay.size == full.replay.size > 0
    for name in ("obs", "action", "reward", "next_obs", "expert"):
        np.testing.assert_array_equal(getattr(lean.replay, name), getattr(full.replay, name), err_msg=name)
    assert collection_policy(cfg, full, 0.1).world_moves_unused
