"""A drone process: K drones (default 1), each with its own MAVLink system id, Encoder and subscription.

Life of a process::

    join (world/join queryable, one request per drone)  ->  fetch world/config (JSON: config, algo, seed)
    -> per drone: subscribe drone/<id>/down, declare liveliness alive/drone/<id>, send HEARTBEAT
    -> every tick: decode the K observations, ``policy.act`` once on the K rows, send K EMBER_ACTIONs
    -> on EMBER_TICK with EPISODE_END: flush transitions, exit 0 (``stay=True``: wait for the next mission)
    -> if the world's liveliness token disappears: forget the mission and join again (same ids if free).

While a trainer is alive (``alive/trainer``) each drone streams its (s, a, r, s', done) transitions in
batches (payloads.encode_transitions) to ``trainer/transitions``; the reward of tick t arrives in the
observation of tick t+1.  New weights on ``trainer/policy`` replace the Q-network of rl/hg policies
between ticks; every EMBER_ACTION carries the version it was chosen with.

The node owns its Zenoh runtime, publishers and subscribers (the ``_on_*`` callbacks run on Zenoh's threads
and hand the loop what came through queues, events and ``gossip_cv``) and composes the pure parts of
agent/: the policy (agent.factory) and the transition builder (agent.experience).  Its other jobs have a module
each: joining and the config (nodes.membership), the weights from the trainer (nodes.policy_swap) and, in
gossip mode, the exchange with the other drones and their own maps (nodes.peer_gossip, over comms.peer).

Set ``OPENBLAS_NUM_THREADS=1`` / ``OMP_NUM_THREADS=1`` in the environment before numpy is imported (the
``emberswarm agent`` command and ``emberswarm run`` do).
"""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from agent.experience import TransitionBuilder
from agent.learned import input_kind, network_features
from core.config import from_dict
from protocol import constants as C
from protocol import keys, messages, payloads
from protocol.codec import Decoder, Encoder
from protocol.envelope import PayloadAuth, Sealer
from protocol.errors import ProtocolError
from protocol.observation_codec import encode_action, observations_from_fields
from protocol.runtime import Runtime
from protocol.signing import SigningKey

from .membership import Membership
from .peer_gossip import PeerGossip
from .policy_swap import PolicySwap


@dataclass
class Drone:
    id: int
    enc: Encoder
    decoder: Decoder
    sealer: Sealer  # its payloads (transitions, gossip batches) in their envelopes (protocol.envelope)
    pub: object = None
    sub: object = None
    token: object = None
    last_tick: int = -1
    buf: list = field(default_factory=list)  # pending transitions


DOWN_ALLOWED = frozenset({C.MSG_OBSERVATION, 0})  # what a drone's down key carries: observations, heartbeats


class WorldGone(Exception):
    pass


class AgentNode:
    """A drone process: join, fly its drones tick by tick (policy, gossip), leave or rejoin."""

    def __init__(self, *, mission: str = "default", mode: str = "peer", connect=(), listen=(),
                 ids: list[int] | None = None, count: int = 1, algo: str | None = None,
                 policy_path: str | None = None, stay: bool = False, batch: int = 32,
                 group_timeout: float = 0.05, join_wait: float = 600.0, lease_ms: int | None = None,
                 stats_path: str | None = None, log=None) -> None:
        keys.check_mission(mission)
        self.mission, self.mode, self.connect, self.listen = mission, mode, list(connect), list(listen)
        self.requested = list(ids) if ids else [0] * count
        self.algo_arg, self.policy_path, self.stay = algo, policy_path, stay
        self.batch, self.group_timeout, self.join_wait, self.lease_ms = batch, group_timeout, join_wait, lease_ms
        self.stats_path = stats_path
        self.log = log or (lambda msg: print(f"[agent] {msg}", flush=True))
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()  # (drone id, frame) from every drone's down key
        self.world_alive = threading.Event()
        self.world_gone = threading.Event()
        self.ended = threading.Event()
        self.stop_flag = threading.Event()
        # Mission secret from EMBERSWARM_SIGNING_KEY / _FILE; None leaves MAVLink signing off.
        self.signing_key = SigningKey.from_env()
        self.tick_decoder = Decoder(signing_key=self.signing_key)
        self.auth = PayloadAuth(self.signing_key)  # the payloads beside the frames: protocol.envelope
        self.transitions_key = keys.trainer_transitions(mission)
        self.drones: list[Drone] = []
        self.experience = TransitionBuilder()  # each drone's chosen move, waiting for its reward
        self.membership = Membership(mission, self.signing_key, self.auth, self.stop_flag, strict_ids=bool(ids),
                                     join_wait=join_wait, log=self.log)
        self.gossip = PeerGossip(mission, self.signing_key, self.auth, self._count_rejected, self._refused)
        self.live_drones = 0  # live drones of the last tick (EMBER_TICK)
        self.policy = None
        self.cfg = None
        self.stats = {"ticks": 0, "actions": 0, "transitions_sent": 0, "policy_swaps": 0, "rejected": {},
                      "joins": 0, "cpu_mission_s": 0.0}
        # the weights: only the trainer's, judged once, swapped between ticks (nodes.policy_swap)
        self.policies = PolicySwap(self.auth, keys.trainer_policy(mission), self.stats, self.log, self._refused)
        self._cpu0: float | None = None


    # ------------------------------------------------------------------ callbacks
    def _on_world_alive(self, sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.world_gone.clear()
            self.world_alive.set()
        else:
            self.world_alive.clear()
            self.world_gone.set()
            self.inbox.put(None)

    def _on_tick(self, sample) -> None:
        msg = self.tick_decoder.try_decode(sample.payload.to_bytes(), expected_sysid=C.SYSID_WORLD,
                                           allowed={C.MSG_TICK})
        if msg is None:
            return
        self.live_drones = int(msg.drones)
        if msg.flags & C.TICK_EPISODE_END:
            self.ended.set()
            self.inbox.put(None)
            self.gossip.wake()

    def _refused(self, err: ProtocolError) -> None:
        """A payload refused (counted in ``auth.rejected`` by reason): logged the first time of each reason."""
        if self.auth.rejected[err.reason] == 1:
            self.log(f"refused a payload ({err}); further ones of this reason are counted, not logged")

    def _count_rejected(self, reason: str) -> None:
        self.stats["rejected"][reason] = self.stats["rejected"].get(reason, 0) + 1

    def _down_cb(self, drone_id: int):
        def cb(sample) -> None:
            self.inbox.put((drone_id, sample.payload.to_bytes()))
        return cb

    # ------------------------------------------------------------------ transitions
    def _flush(self, d: Drone, version: int) -> None:
        if not d.buf:
            return
        obs = np.stack([b[0] for b in d.buf]).astype(np.float32)
        nxt = np.stack([b[3] for b in d.buf]).astype(np.float32)
        t = payloads.Transitions(d.id, version, obs, np.array([b[1] for b in d.buf], dtype=np.int64),
                                 np.array([b[2] for b in d.buf], dtype=np.float32), nxt,
                                 np.zeros(len(d.buf), dtype=bool))
        try:
            self.tr_pub.put(d.sealer.seal(self.transitions_key, payloads.encode_transitions(t)))
            self.stats["transitions_sent"] += len(d.buf)
        except ProtocolError as err:
            self.log(f"dropped transitions: {err}")
        d.buf = []

    # ------------------------------------------------------------------ the mission
    def run(self) -> int:
        m = self.mission
        with Runtime(self.mode, self.connect, self.listen, self.lease_ms) as rt:
            try:
                rt.alive_subscriber(keys.alive_world(m), self._on_world_alive)
                rt.alive_subscriber(keys.alive_trainer(m), self.policies.on_trainer_alive)
                rt.subscriber(keys.world_tick(m), self._on_tick)
                rt.subscriber(keys.trainer_policy(m), self.policies.on_policy)
                self.tr_pub = rt.publisher(keys.trainer_transitions(m))
                while not self.stop_flag.is_set():
                    try:
                        self._mission(rt)
                    except WorldGone:
                        self.log("the world went away: joining again")
                        self._leave(rt)
                        self.world_gone.clear()
                        continue
                    if self.ended.is_set():
                        self._flush_all(final=True)
                        self._leave(rt)
                        if not self.stay:
                            break
                        self.ended.clear()
                        self.log("mission ended: waiting for the next one")
                        time.sleep(1.0)
                return 0
            finally:
                self._write_stats()

    def _leave(self, rt: Runtime) -> None:
        for d in self.drones:
            for h in (d.sub, d.token, d.pub):
                if h is not None:
                    rt.release(h)
        self.requested = [d.id for d in self.drones] or self.requested
        self.drones = []
        while True:
            try:
                self.inbox.get_nowait()
            except queue.Empty:
                break

    def _mission(self, rt: Runtime) -> None:
        if self.policy is None:
            # The first policy is built before joining: the world frees a joined drone that sends nothing within
            # its join timeout (10 s), and a drone with no policy file waits here for the trainer's first weights,
            # which a trainer still starting (torch, its config) can take longer than that to publish.
            early = self.membership.config(rt, wait_s=self.join_wait)
            self._algo = self.algo_arg or early["algo"]
            self.policy = self.policies.first_policy(from_dict(early["config"]), self._algo, self.policy_path,
                                                     self.stop_flag)
        ids = [self.membership.join(rt, r) for r in self.requested]
        self.stats["joins"] += len(ids)
        self.stats["ids"] = ids
        self._write_stats()
        conf = self.membership.config(rt)
        cfg = self.cfg = from_dict(conf["config"])
        algo = self.algo_arg or conf["algo"]
        seed = int(conf["episode_seed"])
        if self.policy is None or getattr(self, "_algo", None) != algo:
            self.policy = self.policies.first_policy(cfg, algo, self.policy_path, self.stop_flag)
            self._algo = algo
        self.policy.reset()
        self.ended.clear()
        block = zenoh.CongestionControl.BLOCK
        # Each subscriber's callback runs on a Python thread of its own unless direct (on Zenoh's network
        # thread): with K drones a process, K threads taking turns at one frame each cost more than the network
        # thread taking the GIL.  Measured: 50 subscribers in one process (a micro-benchmark), ~10 us less CPU a
        # frame direct; in `bench distributed` with one drone a process, agent CPU 1.17 ms a tick on its own
        # thread against 1.40 direct.
        direct = len(ids) > 1
        self.drones = []
        for i in ids:
            d = Drone(i, Encoder(i, C.COMP_AGENT, signing_key=self.signing_key), Decoder(signing_key=self.signing_key),
                      self.auth.sealer(i))
            d.sub = rt.subscriber(keys.drone_down(self.mission, i), self._down_cb(i), direct=direct)
            d.token = rt.token(keys.alive_drone(self.mission, i))
            d.pub = rt.publisher(keys.drone_up(self.mission, i), congestion_control=block)
            self.drones.append(d)
        by_id = {d.id: d for d in self.drones}
        self.gossip.start(rt, cfg, seed, ids, conf, self.log)
        for d in self.drones:
            d.pub.put(messages.heartbeat_frame(d.enc))
        self.log(f"flying drones {ids} with {algo} (mission {self.mission!r}, seed {seed})")
        try:
            self._fly(by_id, seed)
        finally:
            if self._cpu0 is not None:
                # read once a mission, not once a tick: under load process_time() took 0.3-0.6 ms a call here
                # (the CPU time of every thread of the process), ~5 % of a 50-drone process's time
                self.stats["cpu_mission_s"] = time.process_time() - self._cpu0
            self.gossip.stop(rt)

    def _fly(self, by_id: dict[int, Drone], seed: int) -> None:
        pending: dict[int, dict[int, object]] = {}  # tick -> drone id -> its checked EMBER_OBSERVATION's fields
        first_seen: dict[int, float] = {}
        last_hb = time.monotonic()
        k = len(by_id)
        while not self.stop_flag.is_set():
            if self.ended.is_set():
                break
            if self.world_gone.is_set():
                raise WorldGone
            try:
                item = self.inbox.get(timeout=self.group_timeout if pending else 0.5)
            except queue.Empty:
                item = None
            if item is not None:
                drone_id, data = item
                d = by_id.get(drone_id)
                if d is not None:
                    try:
                        msgid, _, fields = d.decoder.decode_fields(
                            data, expected_sysid=drone_id, expected_compid=C.COMP_VEHICLE, allowed=DOWN_ALLOWED,
                            last_tick=max(d.last_tick, 0))
                    except ProtocolError:
                        msgid = None  # counted in the drone's decoder
                    if msgid == C.MSG_OBSERVATION:
                        if fields.tick > d.last_tick or d.last_tick < 0:
                            d.last_tick = fields.tick
                            pending.setdefault(fields.tick, {})[drone_id] = fields
                            first_seen.setdefault(fields.tick, time.monotonic())
            now = time.monotonic()
            for tick in sorted(pending):
                group = pending[tick]
                newer = any(t > tick for t in pending)
                if self.gossip.peer is None:
                    complete, wait = len(group) == k, self.group_timeout
                else:
                    # Gossip needs the whole group: every drone of ours that flew the last tick (a drone the
                    # world lost sends nothing more); a busy machine may deliver them tens of ms apart.
                    expected = sum(1 for i, d in by_id.items() if i in group or d.last_tick == tick - 1)
                    complete, wait = len(group) >= expected, self.gossip.wait_s
                if complete or newer or now - first_seen[tick] >= wait:
                    self._act(tick, group, by_id, seed, act_by=first_seen[tick] + self.gossip.wait_s)
                    del pending[tick]
                    del first_seen[tick]
            if now - last_hb > 1.0:
                for d in by_id.values():
                    d.pub.put(messages.heartbeat_frame(d.enc))
                last_hb = now

    def _act(self, tick: int, group: dict[int, object], by_id: dict[int, Drone], seed: int,
             act_by: float) -> None:
        """Act for the drones of ``group`` (the checked fields of their observations, joined here at once; in
        gossip mode after the others' gossip, waited for until the monotonic time ``act_by``)."""
        if self._cpu0 is None:
            self._cpu0 = time.process_time()
        self.policies.maybe_swap(self.policy, self._drop_transitions_in_flight)
        ids = sorted(group)
        obs = observations_from_fields(ids, [group[i] for i in ids])
        if self.gossip.peer is not None:
            obs = self.gossip.exchange(obs, by_id, self.live_drones, self.ended, act_by)
        actions = self.policy.act(obs, seed)
        version = int(getattr(self.policy, "policy_version", 0))
        for i, move, drop in zip(ids, actions.move.tolist(), actions.drop.tolist(), strict=True):
            d = by_id[i]
            d.pub.put(encode_action(tick, move, drop, version, d.enc))
        self.stats["ticks"] += 1
        self.stats["actions"] += len(ids)
        self.stats["policy_version"] = version
        if self.policies.trainer_alive.is_set():
            # the features of the network flown (what the trainer learns), else the scenario's
            feats = network_features(obs, input_kind(self.cfg, getattr(self.policy, "qnet", None)), self.cfg, seed)
            done = self.experience.close(obs, feats)
            self.experience.open(obs, feats, actions.move)
            for k, i in enumerate(done.drone_id.tolist()):
                d = by_id[i]
                d.buf.append((done.obs[k], int(done.action[k]), float(done.reward[k]), done.next_obs[k]))
                if len(d.buf) >= self.batch:
                    self._flush(d, version)
        else:
            self.experience.clear()

    def _drop_transitions_in_flight(self) -> None:
        """The trainer's new network reads other features: what the drones hold was built on the old ones."""
        for d in self.drones:
            d.buf.clear()
        self.experience.clear()

    def _flush_all(self, final: bool = False) -> None:
        version = int(getattr(self.policy, "policy_version", 0))
        for d in self.drones:
            if self.policies.trainer_alive.is_set():
                self._flush(d, version)
        self.experience.clear()

    def _write_stats(self) -> None:
        """The counters as JSON (also right after joining, so that a supervisor knows a killed process's
        drone ids); atomic, and repeatable: the decoders' counts are added to a copy."""
        if not self.stats_path:
            return
        out = dict(self.stats)
        rej: dict = dict(self.stats["rejected"])
        for dec in [d.decoder for d in self.drones] + [self.gossip.decoder]:
            for k, v in dec.rejected.items():
                rej[k] = rej.get(k, 0) + v
        out["rejected"] = rej
        out["rejected_payloads"] = dict(sorted(self.auth.rejected.items()))
        if self.gossip.peer is not None:
            out["link_peer"] = self.gossip.peer.finish()
        out["cpu_total_s"] = time.process_time()
        out["drones"] = len(self.requested)
        tmp = f"{self.stats_path}.tmp"
        with open(tmp, "w") as f:
            json.dump(out, f)
        os.replace(tmp, self.stats_path)
