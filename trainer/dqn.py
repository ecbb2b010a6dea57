"""DQN for the shared Q-network (PAPER.md, MADQN; Eq. 5), CleanRL style.

One online network, one target network (a copy, hard-synced every ``cfg.target_sync`` updates), Adam
with ``cfg.lr``, the shared replay buffer of ``cfg.replay_size`` transitions.  The paper's Eq. 5 is the
squared TD error against max_a' Q_target(s', a') (``loss = "mse"``, ``double_dqn = false``,
``max_grad_norm = 0``).  Our defaults add what DQN needs to learn stably here, each its own key:

    a* = argmax_a' Q_online(s', a')  (double DQN, van Hasselt 2016: the max of noisy estimates is biased up)
    y  = r + gamma * (1 - done) * Q_target(s', a*)
    L  = mean_B huber(Q_online(s, a) - y)   (smooth L1: a drop that puts out 25 cells is a rare large reward)

and the gradient's global norm is clipped to ``max_grad_norm``.  Every hyperparameter comes from
:class:`core.config.TrainConfig`.

The simulator's training loop is expected to call, per tick, ``dqn.replay.add_batch(...)`` and
``dqn.train_tick()`` (or ``dqn.update(batch)`` directly), per episode ``epsilon(episode, cfg)``,
and at the end ``dqn.save_policy(path)`` / ``dqn.checkpoint(path)``.
"""

from __future__ import annotations

import copy
import dataclasses
import os
from pathlib import Path

import torch
import torch.nn.functional as F

from agent.qnetwork import NumpyQNetwork
from core.config import PolicyConfig, TrainConfig, from_dict
from core.observation import RESIDUAL_KEY
from trainer.host import resolve_precision
from trainer.qnet import N_ACTIONS, OBS_DIM, QNetwork, policy_arrays, policy_metadata, save_policy
from trainer.replay import REPLAY_ARRAYS, Batch, ReplayBuffer

CHECKPOINT_VERSION = 1


def epsilon(episode: int, cfg: TrainConfig) -> float:
    """Exponential decay: ``eps_start`` at episode 0, ``eps_end`` at episode ``episodes - 1``.

    ``eps(k) = eps_start * (eps_end / eps_start) ** (k / (episodes - 1))``, with k clamped to
    ``[0, episodes - 1]``.  With one episode it is ``eps_start``; with ``eps_end = 0`` it is
    ``eps_start`` at episode 0 and 0 afterwards (an exponential cannot reach 0).
    """
    last = cfg.episodes - 1
    if last <= 0 or cfg.eps_start <= 0:
        return float(cfg.eps_start)
    frac = min(max(episode, 0), last) / last
    if frac == 1.0:
        return float(cfg.eps_end)
    return float(cfg.eps_start * (cfg.eps_end / cfg.eps_start) ** frac)


def resolve_device(device: str) -> torch.device:
    """``"cpu"``, ``"cuda"`` (fails if no GPU) or ``"auto"`` (cuda when available)."""
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(f"device {device!r} was asked for but torch sees no CUDA GPU; use 'cpu' or 'auto'")
    return dev


def set_determinism(seed: int, device: torch.device) -> None:
    """Seed torch and ask for deterministic kernels (global torch state; warn-only where unsupported)."""
    if device.type == "cuda":
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)


class DQN:
    """Online + target Q-networks, Adam, the shared replay buffer and the counters."""

    def __init__(self, cfg: TrainConfig, seed: int = 0, device: str = "cpu", obs_dim: int = OBS_DIM,
                 n_actions: int = N_ACTIONS, deterministic: bool = True, policy: PolicyConfig | None = None):
        self.cfg = cfg
        self.seed = int(seed)
        self.device = resolve_device(device)
        self.precision = resolve_precision(cfg.precision, self.device)  # "auto" resolved once, here
        if deterministic:
            set_determinism(self.seed, self.device)
        else:
            torch.manual_seed(self.seed)
        policy = policy or PolicyConfig()
        self.online = QNetwork(obs_dim, n_actions, cfg.hidden, policy.prior_scale(), policy.residual_in
                               ).to(self.device)
        self.target = copy.deepcopy(self.online)
        self.target.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=cfg.lr, fused=cfg.fused_adam or None)
        self.replay = ReplayBuffer(cfg.replay_size, obs_dim, seed=self.seed)
        self.updates = 0  # gradient steps taken
        self.episode = 0  # free for the training loop to advance; saved in checkpoints
        self.ticks = 0  # likewise (environment ticks seen)
        # The loop's own resumable state: plain python values and torch tensors only (the checkpoint is
        # read back with torch.load(weights_only=True)).
        self.extra: dict = {}

    @property
    def obs_dim(self) -> int:
        return self.online.obs_dim

    @property
    def n_actions(self) -> int:
        return self.online.n_actions

    @property
    def residual_scale(self) -> float:
        """policy.residual's scale of the network (0: the plain MLP)."""
        return float(getattr(self.online, RESIDUAL_KEY)) if self.online.residual else 0.0

    @property
    def residual_in(self) -> str:
        return self.online.residual_in

    # ------------------------------------------------------------------ learning
    def _tensors(self, batch: Batch):
        dev = self.device
        obs = torch.as_tensor(batch.obs, dtype=torch.float32, device=dev)
        action = torch.as_tensor(batch.action, dtype=torch.int64, device=dev)
        reward = torch.as_tensor(batch.reward, dtype=torch.float32, device=dev)
        next_obs = torch.as_tensor(batch.next_obs, dtype=torch.float32, device=dev)
        done = torch.as_tensor(batch.done, dtype=torch.float32, device=dev)
        return obs, action, reward, next_obs, done

    def td_loss(self, batch: Batch) -> torch.Tensor:
        """TD loss of ``batch`` (``cfg.loss``: squared or Huber) against the target network, with double-DQN
        targets when ``cfg.double_dqn`` (differentiable in ``online``)."""
        return self._td_loss(batch)[0]

    def _forward(self, net: torch.nn.Module, obs: torch.Tensor) -> torch.Tensor:
        """``net(obs)`` in the update's precision (``cfg.precision``), returned as fp32."""
        if self.precision == "fp32":
            return net(obs)
        with torch.autocast(self.device.type, dtype=torch.bfloat16):
            return net(obs).float()

    def _td_loss(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """The TD loss and Q_online(s, .) of the batch (the margin loss reuses the forward pass)."""
        obs, action, reward, next_obs, done = self._tensors(batch)
        with torch.no_grad():
            target_q = self._forward(self.target, next_obs)
            if self.cfg.double_dqn:
                best = self.online.choice(next_obs, self._forward(self.online, next_obs)).argmax(dim=1, keepdim=True)
                next_q = target_q.gather(1, best).squeeze(1)
            elif self.online.residual and self.online.residual_in == "choice":  # a' as the anchored policy picks it
                best = self.target.choice(next_obs, target_q).argmax(dim=1, keepdim=True)
                next_q = target_q.gather(1, best).squeeze(1)
            else:
                next_q = target_q.max(dim=1).values
            y = reward + self.cfg.gamma * (1.0 - done) * next_q
        q_all = self._forward(self.online, obs)
        q = q_all.gather(1, action.unsqueeze(1)).squeeze(1)
        return (F.smooth_l1_loss(q, y) if self.cfg.loss == "huber" else F.mse_loss(q, y)), q_all

    def margin_loss(self, q_all: torch.Tensor, expert: torch.Tensor | object) -> torch.Tensor:
        """DQfD's large-margin loss (Hester et al. 2018) toward the heuristic's move a_H, over the rows that
        have one (``expert`` >= 0): mean of max_a [Q(s, a) + l(a_H, a)] - Q(s, a_H), with l = ``margin_gap``
        for a != a_H and 0 for a_H.  It is 0 once a_H leads every other move by the gap."""
        expert = torch.as_tensor(expert, dtype=torch.int64, device=q_all.device)
        keep = expert >= 0
        if not bool(keep.any()):
            return torch.zeros((), device=q_all.device)
        q, a_h = q_all[keep], expert[keep].unsqueeze(1)
        gap = torch.full_like(q, self.cfg.margin_gap).scatter_(1, a_h, 0.0)
        return ((q + gap).max(dim=1).values - q.gather(1, a_h).squeeze(1)).mean()

    def update(self, batch: Batch, margin: float = 0.0) -> float:
        """One Adam step on the TD loss of ``batch`` plus ``margin`` times :meth:`margin_loss` (none at 0:
        the paper's update); syncs the target every ``target_sync`` updates."""
        loss, q_all = self._td_loss(batch)
        if margin > 0 and batch.expert is not None:
            loss = loss + margin * self.margin_loss(q_all, batch.expert)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.max_grad_norm > 0:
            torch.nn.utils.clip_grad_norm_(self.online.parameters(), self.cfg.max_grad_norm)
        self.optimizer.step()
        self.updates += 1
        if self.updates % self.cfg.target_sync == 0:
            self.sync_target()
        return float(loss.detach())

    def sync_target(self) -> None:
        self.target.load_state_dict(self.online.state_dict())

    def ready(self) -> bool:
        """Whether the buffer holds enough transitions to learn (``learning_starts`` and one batch)."""
        return len(self.replay) >= max(self.cfg.learning_starts, 1)

    def train_tick(self, margin: float = 0.0) -> list[float]:
        """``updates_per_tick`` updates on minibatches of ``batch`` sampled from the replay buffer.

        Returns the losses (empty until :meth:`ready`).  Call every ``train_every`` simulation ticks, after
        adding that tick's transitions (:meth:`due` says when).
        """
        if not self.ready():
            return []
        return [self.update(self.replay.sample(self.cfg.batch), margin) for _ in range(self.cfg.updates_per_tick)]

    # ------------------------------------------------------------------ policies
    def due(self, tick: int) -> bool:
        """Whether the loop's tick counter ``tick`` is one on which :meth:`train_tick` runs."""
        return tick % self.cfg.train_every == 0

    def q_mean(self, obs) -> float:
        """Mean of max_a Q_online(s, a) over the observations ``obs`` (M, obs_dim): a training diagnostic."""
        with torch.no_grad():
            x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
            return float(self.online(x).max(dim=1).values.mean()) if len(x) else float("nan")

    def numpy_policy(self) -> NumpyQNetwork:
        """The current online network as a numpy runtime (for in-process acting without a file)."""
        return NumpyQNetwork.from_arrays(policy_arrays(self.online), policy_metadata(self.online))

    def save_policy(self, path: str | Path, metadata: dict | None = None) -> Path:
        """``policy.safetensors`` of the online network, tagged with the training counters and seed."""
        meta = {"updates": self.updates, "episode": self.episode, "seed": self.seed, "gamma": self.cfg.gamma}
        meta.update(metadata or {})
        return save_policy(self.online, path, meta)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        replay = self.replay.state_dict()
        for key in REPLAY_ARRAYS:
            replay[key] = torch.from_numpy(replay[key])
        rng = {"torch": torch.get_rng_state()}
        if self.device.type == "cuda":
            rng["cuda"] = torch.cuda.get_rng_state(self.device)
        return {
            "version": CHECKPOINT_VERSION,
            "cfg": dataclasses.asdict(self.cfg),
            "seed": self.seed,
            "obs_dim": self.obs_dim,
            "n_actions": self.n_actions,
            "residual_scale": self.residual_scale,
            "residual_in": self.residual_in,
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "updates": self.updates,
            "episode": self.episode,
            "ticks": self.ticks,
            "extra": self.extra,
            "replay": replay,
            "rng": rng,
        }

    def checkpoint(self, path: str | Path) -> Path:
        """Write ``trainer.pt``: networks, optimiser, counters, replay contents and RNG states."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        torch.save(self.state_dict(), tmp)
        tmp.replace(path)
        return path

    def load_state_dict(self, state: dict) -> None:
        if state.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"checkpoint version {state.get('version')} is not {CHECKPOINT_VERSION}")
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        for group in self.optimizer.param_groups:
            group["lr"] = self.cfg.lr
        self.updates = int(state["updates"])
        self.episode = int(state["episode"])
        self.ticks = int(state["ticks"])
        self.extra = dict(state["extra"])
        replay = dict(state["replay"])
        for key in REPLAY_ARRAYS:
            if key in replay:
                replay[key] = replay[key].cpu().numpy()
        self.replay.load_state_dict(replay)
        torch.set_rng_state(state["rng"]["torch"].cpu())
        if self.device.type == "cuda" and "cuda" in state["rng"]:
            torch.cuda.set_rng_state(state["rng"]["cuda"].cpu(), self.device)

    @classmethod
    def resume(cls, path: str | Path, cfg: TrainConfig | None = None, device: str = "cpu",
               deterministic: bool = True) -> DQN:
        """Rebuild a :class:`DQN` from :meth:`checkpoint`'s file and continue exactly where it stopped.

        ``cfg`` defaults to the checkpoint's (validated again); a different one may change the schedule
        (episodes, epsilon, target_sync, lr, ...) but not the network shape or the replay capacity.
        """
        state = torch.load(Path(path), map_location="cpu", weights_only=True)
        if cfg is None:
            cfg = from_dict({"train": state["cfg"]}).train
        if list(cfg.hidden) != list(state["cfg"]["hidden"]) or cfg.replay_size != state["cfg"]["replay_size"]:
            raise ValueError(f"checkpoint has hidden={state['cfg']['hidden']}, replay_size="
                             f"{state['cfg']['replay_size']}; cfg asks for {cfg.hidden}, {cfg.replay_size}")
        dqn = cls(cfg, seed=state["seed"], device=device, obs_dim=state["obs_dim"],
                  n_actions=state["n_actions"], deterministic=deterministic,
                  policy=_policy_of(state))
        dqn.load_state_dict(state)
        return dqn


def _policy_of(state: dict) -> PolicyConfig:
    """The [policy] a checkpoint's network was built with (none before policy.residual existed)."""
    scale = float(state.get("residual_scale", 0.0))
    if scale <= 0:
        return PolicyConfig()
    return PolicyConfig(residual=True, residual_scale=scale, residual_in=state.get("residual_in", "q"))
