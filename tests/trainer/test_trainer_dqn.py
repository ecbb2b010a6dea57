"""DQN: the TD update, target sync cadence, epsilon schedule, determinism and exact resume."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from agent.qnetwork import NumpyQNetwork
from core.config import TrainConfig
from trainer.dqn import DQN, epsilon, resolve_device
from trainer.qnet import OBS_DIM
from trainer.replay import Batch


def small_cfg(**kw) -> TrainConfig:
    base = {"hidden": [32, 16], "batch": 32, "replay_size": 500, "learning_starts": 64, "target_sync": 2000,
            "precision": "fp32"}  # the exact-arithmetic checks below are fp32 ("auto" may be bf16 here)
    base.update(kw)
    return TrainConfig(**base)


def random_batch(n: int, seed: int = 0, done_frac: float = 0.1) -> Batch:
    rng = np.random.default_rng(seed)
    return Batch(rng.random((n, OBS_DIM), dtype=np.float32), rng.integers(0, 8, n),
                 rng.standard_normal(n).astype(np.float32), rng.random((n, OBS_DIM), dtype=np.float32),
                 rng.random(n) < done_frac)


def fill(dqn: DQN, n: int, seed: int = 1) -> None:
    b = random_batch(n, seed)
    dqn.replay.add_batch(b.obs, b.action, b.reward, b.next_obs, b.done)


def params_equal(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


# ---------------------------------------------------------------- epsilon
def test_epsilon_schedule_endpoints_monotonic_exponential():
    cfg = TrainConfig()
    eps = np.array([epsilon(k, cfg) for k in range(cfg.episodes)])
    assert eps[0] == pytest.approx(cfg.eps_start) and eps[-1] == pytest.approx(cfg.eps_end)
    assert eps[0] == 0.25 and eps[-1] == 0.05
    assert np.all(np.diff(eps) < 0)
    ratios = eps[1:] / eps[:-1]
    np.testing.assert_allclose(ratios, ratios[0], rtol=1e-12)  # exponential: a constant factor per episode
    assert epsilon(-3, cfg) == eps[0] and epsilon(10_000, cfg) == eps[-1]


def test_epsilon_corner_cases():
    assert epsilon(0, TrainConfig(episodes=1)) == 0.25
    assert epsilon(0, TrainConfig(episodes=2)) == 0.25 and epsilon(1, TrainConfig(episodes=2)) == 0.05
    flat = TrainConfig(eps_start=0.1, eps_end=0.1)
    assert all(epsilon(k, flat) == pytest.approx(0.1) for k in range(50))
    zero = TrainConfig(eps_start=0.0, eps_end=0.0)
    assert epsilon(7, zero) == 0.0
    to_zero = TrainConfig(eps_start=0.2, eps_end=0.0)
    assert epsilon(0, to_zero) == 0.2 and epsilon(1, to_zero) == 0.0 and epsilon(49, to_zero) == 0.0


# ---------------------------------------------------------------- the update
def test_td_loss_matches_the_bellman_target():
    dqn = DQN(small_cfg(loss="mse", double_dqn=False), seed=0)  # the paper's Eq. 5
    b = random_batch(64, seed=3, done_frac=0.5)
    with torch.no_grad():
        q = dqn.online(torch.from_numpy(b.obs)).numpy()[np.arange(64), b.action]
        nxt = dqn.target(torch.from_numpy(b.next_obs)).numpy().max(axis=1)
    y = b.reward + 0.98 * (1.0 - b.done) * nxt
    expected = np.mean((q - y) ** 2)
    assert dqn.td_loss(b).item() == pytest.approx(expected, rel=1e-5)


def test_double_dqn_huber_target():
    """Double DQN: the online network picks a', the target rates it; Huber (smooth L1) on the TD error."""
    dqn = DQN(small_cfg(loss="huber", double_dqn=True), seed=0)
    b = random_batch(64, seed=5, done_frac=0.3)
    with torch.no_grad():  # a target that differs from the online network, or both targets coincide
        for p in dqn.target.parameters():
            p.add_(0.3 * torch.randn_like(p))
        q = dqn.online(torch.from_numpy(b.obs)).numpy()[np.arange(64), b.action]
        pick = dqn.online(torch.from_numpy(b.next_obs)).numpy().argmax(axis=1)
        nxt = dqn.target(torch.from_numpy(b.next_obs)).numpy()[np.arange(64), pick]
    err = np.abs(q - (b.reward + 0.98 * (1.0 - b.done) * nxt))
    expected = np.mean(np.where(err < 1.0, 0.5 * err**2, err - 0.5))
    assert dqn.td_loss(b).item() == pytest.approx(expected, rel=1e-5)
    plain = DQN(small_cfg(loss="huber", double_dqn=False), seed=0)
    plain.online.load_state_dict(dqn.online.state_dict())
    plain.target.load_state_dict(dqn.target.state_dict())
    assert plain.td_loss(b).item() != pytest.approx(expected, rel=1e-3)


def test_update_reduces_td_error_on_a_fixed_batch():
    dqn = DQN(small_cfg(target_sync=10**6), seed=0)  # target frozen: a fixed regression problem
    b = random_batch(32, seed=4)
    losses = [dqn.update(b) for _ in range(400)]
    assert dqn.updates == 400
    assert losses[-1] < 0.05 * losses[0], (losses[0], losses[-1])
    assert dqn.td_loss(b).item() < 0.05 * losses[0]


def test_target_sync_cadence():
    n = 5
    dqn = DQN(small_cfg(target_sync=n), seed=0)
    assert params_equal(dqn.online, dqn.target)
    b = random_batch(32, seed=5)
    for k in range(1, 3 * n + 1):
        dqn.update(b)
        if k % n == 0:
            assert params_equal(dqn.online, dqn.target), k
        else:
            assert not params_equal(dqn.online, dqn.target), k
    assert not any(p.requires_grad for p in dqn.target.parameters())


def test_train_tick_waits_for_learning_starts_then_does_updates_per_tick():
    dqn = DQN(small_cfg(learning_starts=100, updates_per_tick=3), seed=0)
    fill(dqn, 99)
    assert dqn.train_tick() == [] and dqn.updates == 0
    fill(dqn, 1, seed=2)
    losses = dqn.train_tick()
    assert len(losses) == 3 and dqn.updates == 3 and all(np.isfinite(losses))
    assert DQN(small_cfg(learning_starts=0, updates_per_tick=0), seed=0).train_tick() == []


def test_same_seed_same_run_different_seed_different_init():
    def run(seed):
        dqn = DQN(small_cfg(), seed=seed)
        fill(dqn, 200)
        losses = [loss for _ in range(5) for loss in dqn.train_tick()]
        return dqn, losses

    a, la = run(11)
    b, lb = run(11)
    c, _ = run(12)
    assert la == lb and params_equal(a.online, b.online)
    assert not params_equal(a.online, c.online)


# ---------------------------------------------------------------- policies and checkpoints
def test_save_policy_and_numpy_policy_agree_with_online(tmp_path):
    dqn = DQN(small_cfg(), seed=0)
    fill(dqn, 100)
    dqn.train_tick()
    obs = np.random.default_rng(0).random((20, OBS_DIM), dtype=np.float32)
    with torch.no_grad():
        expected = dqn.online(torch.from_numpy(obs)).numpy()
    loaded = NumpyQNetwork.load(dqn.save_policy(tmp_path / "policy.safetensors", {"run": "t"}))
    np.testing.assert_allclose(loaded.q_values(obs), expected, atol=1e-5, rtol=0)
    np.testing.assert_allclose(dqn.numpy_policy().q_values(obs), expected, atol=1e-5, rtol=0)
    assert loaded.metadata["updates"] == "1" and loaded.metadata["run"] == "t"


def test_resume_continues_exactly_like_an_uninterrupted_run(tmp_path):
    cfg = small_cfg(target_sync=7, replay_size=300)
    a = DQN(cfg, seed=3)
    fill(a, 350)  # wraps the buffer
    for _ in range(10):
        a.train_tick()
    a.episode, a.ticks, a.extra = 4, 1234, {"best_return": 1.5, "history": [1, 2]}
    path = a.checkpoint(tmp_path / "ckpt" / "trainer.pt")
    assert not path.with_name("trainer.pt.tmp").exists()
    torch.manual_seed(999)  # disturb the global RNG between checkpoint and resume
    np.random.default_rng(0).random(5)

    b = DQN.resume(path)
    assert (b.updates, b.episode, b.ticks, b.extra) == (10, 4, 1234, {"best_return": 1.5, "history": [1, 2]})
    assert b.cfg == cfg and len(b.replay) == 300 and b.replay.pos == a.replay.pos
    loss_a = [x for _ in range(6) for x in a.train_tick()]  # crosses a target sync (update 14)
    loss_b = [x for _ in range(6) for x in b.train_tick()]
    assert loss_a == loss_b
    assert params_equal(a.online, b.online) and params_equal(a.target, b.target)
    for sa, sb in zip(a.optimizer.state.values(), b.optimizer.state.values(), strict=True):
        assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert torch.equal(a.state_dict()["rng"]["torch"], b.state_dict()["rng"]["torch"])


def test_resume_checks_the_config(tmp_path):
    a = DQN(small_cfg(), seed=0)
    path = a.checkpoint(tmp_path / "trainer.pt")
    with pytest.raises(ValueError, match="hidden"):
        DQN.resume(path, cfg=small_cfg(hidden=[32, 8]))
    b = DQN.resume(path, cfg=dataclasses.replace(small_cfg(), lr=5e-4, episodes=80))
    assert b.optimizer.param_groups[0]["lr"] == 5e-4 and b.cfg.episodes == 80


def test_device_selection():
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(RuntimeError, match="CUDA"):
            resolve_device("cuda")


# ---------------------------------------------------------------- precision and the fused Adam (issue 24, speed)
def test_bf16_update_learns_and_its_loss_stays_close_to_fp32():
    """bf16 computes the products in bfloat16 (8 bits of mantissa): its loss is within a few per cent of the fp32
    loss on the same weights, it differs from it (the option does something), and it still fits a fixed batch."""
    b = random_batch(32, seed=4)
    ref, low = DQN(small_cfg(target_sync=10**6), seed=0), DQN(small_cfg(target_sync=10**6, precision="bf16"), seed=0)
    assert params_equal(ref.online, low.online)
    l32, l16 = ref.td_loss(b).item(), low.td_loss(b).item()
    assert l16 != l32 and abs(l16 - l32) < 0.05 * l32, (l32, l16)
    losses = [low.update(b) for _ in range(400)]
    assert all(np.isfinite(losses)) and losses[-1] < 0.1 * losses[0], (losses[0], losses[-1])
    assert all(p.dtype == torch.float32 for p in low.online.parameters())  # master weights stay fp32


def test_fused_adam_takes_the_reference_adam_step_to_float_rounding():
    ref, fused = DQN(small_cfg(), seed=0), DQN(small_cfg(fused_adam=True), seed=0)
    for k in range(5):
        b = random_batch(32, seed=10 + k)
        ref.update(b), fused.update(b)
    for (name, a), c in zip(ref.online.state_dict().items(), fused.online.state_dict().values(), strict=True):
        torch.testing.assert_close(c, a, rtol=1e-5, atol=1e-6, msg=name)


def test_precision_must_be_named():
    from core.config import ConfigError, load

    with pytest.raises(ConfigError, match="precision"):
        load(None, {"train": {"precision": "fp16"}})
