"""Micro benchmark of the learning core: DQN updates per second and numpy Q-network forward time.

Uses the network and minibatch size of the given config (the paper's 54 -> 1024 -> 512 -> 8 at batch 512
by default) on random data; it measures speed only, nothing is learned.
"""

from __future__ import annotations

import dataclasses
import platform
import time

import numpy as np

from core.config import Config, TrainConfig
from core.observation import OBS_DIMS

from ..flags import CONFIG, flag

REFERENCE_ROUNDS = 3  # alternating rounds of (reference, config) when the config's arithmetic is not the reference's


def _timed(fn, seconds: float, min_calls: int) -> tuple[int, float]:
    """Call ``fn`` until ``seconds`` have passed and at least ``min_calls`` calls; (calls, elapsed s)."""
    calls = 0
    start = time.perf_counter()
    while True:
        fn()
        calls += 1
        elapsed = time.perf_counter() - start
        if calls >= min_calls and elapsed >= seconds:
            return calls, elapsed


def run_bench(cfg: Config | TrainConfig, device: str = "cpu", seconds: float = 2.0, seed: int = 0) -> dict:
    """Measure ``update`` throughput (sampling included) and the numpy forward pass for all drones.

    ``cfg`` is a full :class:`Config` (drone count from ``cfg.drones.count``) or a bare
    :class:`TrainConfig` (drone count = the default :class:`DroneConfig`'s).  ``seconds`` is the
    measuring time of each part.
    """
    # torch only when this bench runs: the bench parser imports this module for its flags
    import torch

    from trainer.dqn import DQN, resolve_device
    from trainer.host import host_record, resolve_precision

    full = cfg if isinstance(cfg, Config) else Config(train=cfg)
    asked = full.train.precision
    tc = dataclasses.replace(full.train, precision=resolve_precision(asked, resolve_device(device)))  # "auto" resolved
    drones = full.drones.count
    rng = np.random.default_rng(seed)

    def timed_dqn(train_cfg: TrainConfig) -> tuple[DQN, int, float]:
        """A DQN of ``train_cfg`` on a random replay, and (calls, elapsed s) of its updates."""
        dqn = DQN(train_cfg, seed=seed, device=device, deterministic=False, obs_dim=OBS_DIMS[full.observation.kind],
                  policy=full.policy)
        data = np.random.default_rng(seed)
        fill = min(train_cfg.replay_size, max(4 * train_cfg.batch, train_cfg.learning_starts, 1))
        dqn.replay.add_batch(
            data.random((fill, dqn.obs_dim), dtype=np.float32), data.integers(0, dqn.n_actions, fill),
            data.standard_normal(fill).astype(np.float32) * 0.1, data.random((fill, dqn.obs_dim), dtype=np.float32),
            data.random(fill) < 0.01)

        def step() -> None:
            dqn.update(dqn.replay.sample(train_cfg.batch))

        for _ in range(3):  # warm-up (allocator, Adam state)
            step()
        return dqn, *_timed(step, seconds, min_calls=5)  # update() reads the loss back: each call syncs

    # The update's arithmetic against the reference (fp32, Adam's loop) in the same run, alternating, when the
    # config asks for another (train.precision, train.fused_adam): this machine's speed drifts between runs.
    reference = dataclasses.replace(tc, precision="fp32", fused_adam=False)
    compare = reference != tc
    reference_ms, update_ms = [], []
    for _ in range(REFERENCE_ROUNDS if compare else 1):
        if compare:
            _, ref_calls, ref_elapsed = timed_dqn(reference)
            reference_ms.append(1000.0 * ref_elapsed / ref_calls)
        dqn, calls, elapsed = timed_dqn(tc)
        update_ms.append(1000.0 * elapsed / calls)
    ms = float(np.median(update_ms))
    policy = dqn.numpy_policy()
    feats = rng.random((max(drones, 1), dqn.obs_dim), dtype=np.float32)
    u = rng.random((2, feats.shape[0]))
    times = []
    for _ in range(5):
        policy.act(feats, u[0], u[1], 0.05)
    deadline = time.perf_counter() + seconds
    while len(times) < 20 or time.perf_counter() < deadline:
        t0 = time.perf_counter()
        policy.q_values(feats)
        times.append(time.perf_counter() - t0)
    one = feats[:1]
    times_one = []
    for _ in range(200):
        t0 = time.perf_counter()
        policy.q_values(one)
        times_one.append(time.perf_counter() - t0)

    return {
        "device": str(dqn.device),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "cpu": platform.processor() or platform.machine(),
        "obs_dim": dqn.obs_dim,
        "n_actions": dqn.n_actions,
        "hidden": list(tc.hidden),
        "batch": tc.batch,
        "updates": calls,
        "updates_per_s": 1000.0 / ms,
        "update_ms": ms,
        **({"precision": tc.precision, "fused_adam": tc.fused_adam,
            "reference_update_ms": float(np.median(reference_ms)),
            "speedup_vs_reference": float(np.median(reference_ms)) / ms} if compare else {}),
        "forward_drones": feats.shape[0],
        "forward_ms": 1000.0 * float(np.median(times)),
        "forward_one_ms": 1000.0 * float(np.median(times_one)),
        "host": host_record(asked, dqn.device),
    }


def run_loop_bench(cfg: Config, ticks: int, device: str = "cpu", seed: int = 1, seconds: float = 2.0) -> dict:
    """The training loop's cost per update against :func:`run_bench`'s, in one run: one episode of ``ticks``
    ticks of `train` (one update per tick from the first tick: ``learning_starts`` 0, no evaluation), its wall
    time over its updates, beside the bare update of the same network.  Issue 24's target: within 1.3x."""
    import tempfile

    from trainer.train import train

    c = cfg.replace(world={"ticks": ticks}, train={"episodes": 1, "eval_episodes": 0, "train_every": 1,
                                                   "updates_per_tick": 1, "learning_starts": 0, "init": "none"})
    bare = run_bench(c, device=device, seconds=seconds)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        dqn = train(c, out, seed=seed, device=device, progress=False)
        wall = time.perf_counter() - start
    loop_ms = 1000.0 * wall / max(dqn.updates, 1)
    return {"bench": bare, "loop_ticks": ticks, "loop_updates": dqn.updates, "loop_wall_s": wall,
            "loop_ms_per_update": loop_ms, "ratio_to_bench": loop_ms / bare["update_ms"]}


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (
    CONFIG,
    flag("--device", default="cpu"),
    flag("--loop-ticks", type=int, help="also time one training episode of this many ticks (one update per tick) "
                                        "and report its cost per update against the bench's"),
)


def command(args) -> dict:
    """`emberswarm bench trainer`: a DQN update and the numpy forward pass; the training loop's cost per update."""
    from core import config as config_mod

    cfg = config_mod.load(args.config)
    return (run_loop_bench(cfg, args.loop_ticks, device=args.device) if args.loop_ticks
            else run_bench(cfg, device=args.device))
