"""The trainer process of a distributed mission: transitions in, weights out, checkpoints on disk.

Drone processes publish transition batches (payloads.encode_transitions) on ``trainer/transitions``; the
trainer adds them to the shared replay of :class:`trainer.dqn.DQN` and trains ``updates_per_tick``
updates per tick of experience (a tick = as many transitions as distinct drones have reported).  Every
``train.publish_every`` updates it publishes the online network (payloads.encode_policy, version =
updates + 1) on ``trainer/policy``; it republishes the latest weights every ``republish_s`` seconds for
drones that joined late.  It checkpoints to ``DIR/trainer.pt`` (and ``DIR/policy.safetensors``) every
``checkpoint_s`` seconds and on exit (SIGTERM/SIGINT), and resumes from that file when it exists.

The train config comes from the world's ``world/config`` queryable when a world answers within
``config_wait_s``, else from the ``cfg`` given (the scenario file of ``--config``).
"""

from __future__ import annotations

import json
import queue
import threading
import time
from pathlib import Path

from core.config import Config, from_dict
from protocol import constants as C
from protocol import keys, payloads
from protocol.envelope import PayloadAuth
from protocol.errors import ProtocolError
from protocol.runtime import Runtime
from protocol.world_config import ConfigReader

DRONES = range(C.DRONE_ID_MIN, C.DRONE_ID_MAX + 1)  # the senders of transitions


class TrainerNode:
    """The trainer process: transitions in from the drones, weights out, checkpoints on disk."""

    def __init__(self, out: str | Path, *, cfg: Config | None = None, mission: str = "default", mode: str = "peer",
                 connect=(), listen=(), init_policy: str | None = None, device: str = "cpu",
                 checkpoint_s: float = 30.0, republish_s: float = 5.0, config_wait_s: float = 10.0,
                 lease_ms: int | None = None, log=None, final_train_s: float = 2.0) -> None:
        keys.check_mission(mission)
        self.out = Path(out)
        self.cfg, self.mission, self.mode = cfg or Config(), mission, mode
        self.connect, self.listen, self.lease_ms = list(connect), list(listen), lease_ms
        self.init_policy, self.device = init_policy, device
        self.checkpoint_s, self.republish_s, self.config_wait_s = checkpoint_s, republish_s, config_wait_s
        self.final_train_s = final_train_s  # at stop: seconds to learn from what is still queued
        self.log = log or (lambda msg: print(f"[trainer] {msg}", flush=True))
        self.inbox: queue.Queue = queue.Queue()
        self.stop_flag = threading.Event()
        self.rejected: dict[str, int] = {}
        self.received = 0
        self.drones_seen: set[int] = set()
        self.ticks_trained = 0.0
        # the mission key seals the weights and opens the drones' transitions (protocol.envelope)
        self.auth = PayloadAuth.from_env()
        self.sealer = self.auth.sealer(C.SYSID_TRAINER)
        self.transitions_key, self.policy_key = keys.trainer_transitions(mission), keys.trainer_policy(mission)

    def _on_transitions(self, sample) -> None:
        """Opened here, in arrival order (the replay check needs it); decoded by the training loop."""
        try:
            sender, payload = self.auth.open(self.transitions_key, sample.payload.to_bytes(), senders=DRONES)
        except ProtocolError:
            return  # counted by reason in auth.rejected
        self.inbox.put((sender, payload))

    def _world_config(self, rt: Runtime) -> Config | None:
        reader = ConfigReader(self.auth, self.mission)
        conf = rt.ask(reader.key, wait_s=self.config_wait_s, retry_s=0.3, timeout=1.0, stop=self.stop_flag,
                      payload=reader.request, accept_with=reader.accept)
        if conf is None:
            if reader.mismatch:
                self.log(f"world config refused: {reader.mismatch}")
            return None
        try:
            return from_dict(conf["config"])
        except (ValueError, KeyError) as err:
            self.log(f"world config unusable: {err}")
            return None

    def _dqn(self, cfg: Config):
        import torch

        from core.observation import OBS_DIMS, observation_kind
        from trainer.dqn import DQN

        ckpt = self.out / "trainer.pt"
        if ckpt.exists():
            dqn = DQN.resume(ckpt, cfg.train, device=self.device)
            self.log(f"resumed from {ckpt}: {dqn.updates} updates, {len(dqn.replay)} transitions in replay")
            return dqn
        obs_dim = OBS_DIMS[cfg.observation.kind]
        init = None
        if self.init_policy:
            from agent.qnetwork import NumpyQNetwork

            init = NumpyQNetwork.load(self.init_policy)
            if list(init.hidden) != list(cfg.train.hidden):
                # e.g. the shipped paper-size model under a scenario with a smaller train.hidden
                self.log(f"not starting from {self.init_policy}: its hidden layers {init.hidden} are not "
                         f"train.hidden = {cfg.train.hidden}; starting from fresh weights")
                init = None
            elif init.obs_dim != obs_dim:
                # the network keeps its input (the drones send the features of the network they fly)
                self.log(f"{self.init_policy} reads {observation_kind(init.obs_dim)!r} features "
                         f"({init.obs_dim} inputs): training it on those, not on observation.kind = "
                         f"{cfg.observation.kind!r}")
                obs_dim = init.obs_dim
        dqn = DQN(cfg.train, seed=cfg.world.seed, device=self.device, obs_dim=obs_dim, policy=cfg.policy)
        if init is not None:
            dqn.online.load_state_dict({k: torch.from_numpy(v) for k, v in init.arrays().items()})
            dqn.sync_target()
            self.log(f"initial weights from {self.init_policy}")
        return dqn

    def _drain(self, dqn, item: tuple[int | None, bytes] | None, budget: float) -> int:
        """Add every queued transition batch (``item`` = (sender, payload) first) to the replay, then train the
        ticks of experience they hold (``train_every`` / ``updates_per_tick``) until ``budget`` (a monotonic
        time).  Returns the transitions added."""
        batch = 0
        while item is not None:
            batch += self._add(dqn, *item)
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                item = None
        if batch:
            ticks = batch / max(len(self.drones_seen), 1)
            dqn.ticks += int(round(ticks))
            todo = self.ticks_trained + ticks
            while self.ticks_trained < todo and time.monotonic() < budget and dqn.ready():
                if dqn.due(int(self.ticks_trained)):
                    dqn.train_tick()
                self.ticks_trained += 1
            self.ticks_trained = max(self.ticks_trained, todo - 1)  # drop what the budget cut off
        return batch

    def _add(self, dqn, sender: int | None, raw: bytes) -> int:
        """One transition batch into the replay: its size, or 0 when refused (counted by reason)."""
        try:
            t = payloads.decode_transitions(raw)
        except ProtocolError as err:
            self.rejected[err.reason] = self.rejected.get(err.reason, 0) + 1
            return 0
        if sender is not None and t.drone_id != sender:  # a drone sends its own transitions only
            self.auth.count("wrong_sender")
            return 0
        try:
            dqn.replay.add_batch(t.obs, t.action, t.reward, t.next_obs, t.done)
        except ValueError:  # well-formed, but of another network's input width (e.g. sent before a swap)
            self.rejected["obs_dim"] = self.rejected.get("obs_dim", 0) + 1
            return 0
        self.received += len(t)
        self.drones_seen.add(t.drone_id)
        return len(t)

    def _publish(self, pub, dqn) -> int:
        from trainer.qnet import policy_arrays

        version = dqn.updates + 1
        pub.put(self.sealer.seal(self.policy_key, payloads.encode_policy(version, policy_arrays(dqn.online))))
        return version

    def _save(self, dqn) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        dqn.extra["received"] = self.received
        dqn.checkpoint(self.out / "trainer.pt")
        dqn.save_policy(self.out / "policy.safetensors")
        status = {"updates": dqn.updates, "replay": len(dqn.replay), "received": self.received,
                  "rejected": self.rejected, "rejected_payloads": dict(sorted(self.auth.rejected.items())),
                  "version": dqn.updates + 1}
        (self.out / "trainer_status.json").write_text(json.dumps(status))

    def run(self) -> int:
        m = self.mission
        with Runtime(self.mode, self.connect, self.listen, self.lease_ms) as rt:
            rt.token(keys.alive_trainer(m))
            rt.subscriber(keys.trainer_transitions(m), self._on_transitions)
            pub = rt.publisher(self.policy_key)
            cfg = self._world_config(rt) or self.cfg
            dqn = self._dqn(cfg)
            self.received = int(dqn.extra.get("received", 0))
            tc = cfg.train
            version = self._publish(pub, dqn)
            last_pub_updates, last_pub_t, last_ckpt = dqn.updates, time.monotonic(), time.monotonic()
            self.log(f"training: publish every {tc.publish_every} updates, version {version} published")
            while not self.stop_flag.is_set():
                try:
                    item = self.inbox.get(timeout=0.2)
                except queue.Empty:
                    item = None
                if self._drain(dqn, item, time.monotonic() + 0.5):  # keep draining: never fall far behind
                    if dqn.updates - last_pub_updates >= tc.publish_every:
                        version = self._publish(pub, dqn)
                        last_pub_updates, last_pub_t = dqn.updates, time.monotonic()
                now = time.monotonic()
                if now - last_pub_t > self.republish_s:
                    version = self._publish(pub, dqn)
                    last_pub_updates, last_pub_t = dqn.updates, now
                if now - last_ckpt > self.checkpoint_s:
                    self._save(dqn)
                    last_ckpt = now
            # what arrived before the stop (e.g. a short mission that ended while this process started) is
            # learned from now, not dropped with the inbox
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                item = None
            self._drain(dqn, item, time.monotonic() + self.final_train_s)
            self._save(dqn)
            self.log(f"stopped: {dqn.updates} updates, {self.received} transitions received, "
                     f"checkpoint {self.out / 'trainer.pt'}")
            return 0
