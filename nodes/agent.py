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
agent/: the policy (agent.factory), the transition builder (agent.experience) and, in gossip mode, the
drones' own maps (comms.gossip, through comms.peer); its weights from the trainer are nodes.policy_swap's job.

Set ``OPENBLAS_NUM_THREADS=1`` / ``OMP_NUM_THREADS=1`` in the environment before numpy is imported (the
``emberswarm agent`` command and ``emberswarm run`` do).
"""

from __future__ import annotations

import json
import os
import queue
import random
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from agent.experience import TransitionBuilder
from agent.learned import input_kind, network_features
from comms.peer import Batch, GossipPeer, Report
from core.config import from_dict
from core.observation import Observations
from protocol import constants as C
from protocol import keys, messages, payloads
from protocol.codec import Decoder, Encoder
from protocol.envelope import PayloadAuth, Sealer
from protocol.errors import ProtocolError
from protocol.observation_codec import encode_action, observations_from_fields
from protocol.runtime import Runtime
from protocol.signing import SigningKey
from protocol.world_config import ConfigReader, KeyMismatch

from .policy_swap import PolicySwap

# In gossip mode (link.mode = gossip) a drone acts when the rest of its group and every other drone's gossip of
# the tick have come, or at the latest this long after the tick's first observation: in lockstep a share of the
# world's deadline for actions (an action after it is missed, and the world goes on without it), in realtime a
# fixed wait.  Only a drone that is gone should make the others wait it out: a busy machine delivers the gossip
# of a tick up to several hundred ms apart, and a missed batch changes the maps.
GOSSIP_DEADLINE_SHARE = 0.8
GOSSIP_WAIT_S = 1.0
# A config reply sealed under another key (or none) this many tries in a row: this process holds the wrong key.
KEY_MISMATCH_TRIES = 3


@dataclass
class Drone:
    id: int
    enc: Encoder
    decoder: Decoder
    sealer: Sealer  # its payloads (transitions, gossip batches) in their envelopes (protocol.envelope)
    pub: object = None
    sub: object = None
    peer_pub: object = None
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
        self.strict_ids = bool(ids)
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
        self.peer_decoder = Decoder(signing_key=self.signing_key)
        self.drones: list[Drone] = []
        self.experience = TransitionBuilder()  # each drone's chosen move, waiting for its reward
        self.gossip: GossipPeer | None = None
        self.gossip_wait = GOSSIP_WAIT_S  # seconds from a tick's first observation to act by (gossip mode)
        self.gossip_cv = threading.Condition()
        self.batches: dict[int, dict[int, Batch]] = {}  # send tick -> sender -> batch (link.mode = gossip)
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
            with self.gossip_cv:
                self.gossip_cv.notify_all()

    def _refused(self, err: ProtocolError) -> None:
        """A payload refused (counted in ``auth.rejected`` by reason): logged the first time of each reason."""
        if self.auth.rejected[err.reason] == 1:
            self.log(f"refused a payload ({err}); further ones of this reason are counted, not logged")

    def _on_peer(self, sample) -> None:
        """A gossip batch of another drone: checked (keys, MAVLink, signing) and kept for its tick."""
        key = str(sample.key_expr)
        try:
            sender = keys.parse(key).id
        except ProtocolError as err:
            self._count_rejected(err.reason)
            return
        try:
            _, payload = self.auth.open(key, sample.payload.to_bytes(), senders=(sender,))
        except ProtocolError as err:
            self._refused(err)
            return
        try:
            frames, over = payloads.decode_gossip_batch(payload)
        except ProtocolError as err:
            self._count_rejected(err.reason)
            return
        if self.gossip is None or sender in self.gossip.row or not frames:
            return
        reports = []
        with self.gossip_cv:  # Zenoh may call back from several threads; the decoder keeps replay state
            for f in frames:
                msg = self.peer_decoder.try_decode(f, expected_sysid=sender, expected_compid=C.COMP_AGENT,
                                                   allowed={C.MSG_MAP_GOSSIP})
                if msg is None:
                    return  # counted by the decoder
                reports.append(Report(int(msg.origin), int(msg.tick), int(msg.hops), int(msg.x), int(msg.y),
                                      int(msg.burning)))
            if reports[0].origin != sender or reports[0].hops != 0:
                self._count_rejected("bad_gossip")
                return
            self.batches.setdefault(reports[0].tick, {})[sender] = Batch(sender, reports, over)
            self.gossip_cv.notify_all()

    def _count_rejected(self, reason: str) -> None:
        self.stats["rejected"][reason] = self.stats["rejected"].get(reason, 0) + 1

    def _down_cb(self, drone_id: int):
        def cb(sample) -> None:
            self.inbox.put((drone_id, sample.payload.to_bytes()))
        return cb

    # ------------------------------------------------------------------ joining
    def _join_one(self, rt: Runtime, requested: int) -> int:
        # Every joining process signs as the same "unassigned" system: its own link id keeps the replay
        # check of one requester from refusing another one's older clock.
        enc = Encoder(C.SYSID_UNASSIGNED, C.COMP_AGENT, signing_key=self.signing_key, link_id=os.getpid() % 256)
        dec = Decoder(signing_key=self.signing_key)
        deadline = time.monotonic() + self.join_wait
        req = requested
        while not self.stop_flag.is_set():
            if time.monotonic() > deadline:
                raise TimeoutError(f"no world answered on {keys.world_join(self.mission)} "
                                   f"within {self.join_wait:.0f} s")
            nonce = random.getrandbits(64)
            got = rt.replies(keys.world_join(self.mission),
                             messages.join_request_frame(enc, nonce, C.ROLE_DRONE, req, f"agent-{req or 'any'}"))
            # every reply is read: a second replier cannot hide the world's answer behind its own
            msg = next((m for m in (dec.try_decode(raw, expected_sysid=C.SYSID_WORLD, allowed={C.MSG_JOIN_REPLY})
                                    for raw in got) if m is not None and m.nonce == nonce), None)
            if msg is None:
                time.sleep(0.2)
                continue
            if msg.status == C.JOIN_OK and msg.drone_id:
                return int(msg.drone_id)
            status = C.JOIN_STATUS_NAMES.get(msg.status, str(msg.status))
            if msg.status == C.JOIN_ID_TAKEN and not self.strict_ids:
                req = 0  # our old id is gone: take any free one
                continue
            if msg.status in (C.JOIN_FULL, C.JOIN_ID_TAKEN):
                self.log(f"join refused ({status}); retrying")
                time.sleep(1.0)
                continue
            raise RuntimeError(f"join refused: {status}")
        raise KeyboardInterrupt

    def _fetch_config(self, rt: Runtime, wait_s: float = 30.0) -> dict:
        """The world's config (authenticated when the mission signs); KeyMismatch when the only replies, try
        after try, are sealed under another key than ours (or we have none, or they are not sealed)."""
        reader = ConfigReader(self.auth, self.mission)
        deadline, refused = time.monotonic() + wait_s, 0
        while not self.stop_flag.is_set() and time.monotonic() < deadline:
            conf = rt.ask(reader.key, wait_s=min(1.0, max(deadline - time.monotonic(), 0.0)), payload=reader.request,
                          accept_with=reader.accept, stop=self.stop_flag)
            if conf is not None:
                return conf
            refused = refused + 1 if reader.mismatch else 0
            if refused >= KEY_MISMATCH_TRIES:
                raise KeyMismatch(f"refused by mission {self.mission!r}: {reader.mismatch}")
        raise TimeoutError("the world did not serve its config")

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
            for h in (d.sub, d.token, d.pub, d.peer_pub):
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
            early = self._fetch_config(rt, wait_s=self.join_wait)
            self._algo = self.algo_arg or early["algo"]
            self.policy = self.policies.first_policy(from_dict(early["config"]), self._algo, self.policy_path,
                                                     self.stop_flag)
        ids = [self._join_one(rt, r) for r in self.requested]
        self.stats["joins"] += len(ids)
        self.stats["ids"] = ids
        self._write_stats()
        conf = self._fetch_config(rt)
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
        peer_sub = None
        self.gossip = None
        with self.gossip_cv:
            self.batches = {}
        if cfg.link.mode == "gossip":
            self.gossip = GossipPeer(cfg, seed, ids, int(conf["drones"]), signed=self.signing_key is not None)
            self.gossip_wait = (GOSSIP_DEADLINE_SHARE * float(conf["deadline_ms"]) / 1000.0
                                if conf.get("sync") == "lockstep" and "deadline_ms" in conf else GOSSIP_WAIT_S)
            if cfg.link.peer.get("smoke", cfg.link.smoke) > 0:
                self.log("peer smoke is applied in-process only: drones do not know the fire grid")
            for d in self.drones:
                d.peer_pub = rt.publisher(keys.drone_peer(self.mission, d.id), congestion_control=block)
            rt.declare_keys(keys.each(self.mission, keys.DRONE_PEER, int(conf["drones"])))  # cheap routes
            peer_sub = rt.subscriber(keys.drones_peer(self.mission), self._on_peer)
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
            if peer_sub is not None:
                rt.release(peer_sub)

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
                if self.gossip is None:
                    complete, wait = len(group) == k, self.group_timeout
                else:
                    # Gossip needs the whole group: every drone of ours that flew the last tick (a drone the
                    # world lost sends nothing more); a busy machine may deliver them tens of ms apart.
                    expected = sum(1 for i, d in by_id.items() if i in group or d.last_tick == tick - 1)
                    complete, wait = len(group) >= expected, self.gossip_wait
                if complete or newer or now - first_seen[tick] >= wait:
                    self._act(tick, group, by_id, seed, act_by=first_seen[tick] + self.gossip_wait)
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
        if self.gossip is not None:
            obs = self._gossip(obs, by_id, act_by)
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

    def _gossip(self, obs: Observations, by_id: dict[int, Drone], act_by: float) -> Observations:
        """Broadcast our drones' reports of the last tick, take everyone's, and read our own maps."""
        g, s = self.gossip, obs.tick - 1
        if s > g.last_tick:  # not a late part of a group already gossiped
            for b in g.outgoing(obs):
                d = by_id[b.sender]
                frames = [messages.map_gossip_frame(d.enc, r.tick, r.origin, r.hops, r.x, r.y, r.burning)
                          for r in b.reports]
                d.peer_pub.put(d.sealer.seal(keys.drone_peer(self.mission, d.id),
                                             payloads.encode_gossip_batch(frames, b.over_bandwidth)))
            with self.gossip_cv:
                while (len(self.batches.get(s, {})) + len(obs) < self.live_drones and not self.ended.is_set()
                       and time.monotonic() < act_by):
                    self.gossip_cv.wait(max(act_by - time.monotonic(), 0.001))
                got = self.batches.pop(s, {})
                stale = [t for t in self.batches if t < s]
                for t in stale:
                    self._count_rejected("late_gossip")
                    del self.batches[t]
            for b in got.values():
                g.receive(b)
        return g.advance(obs)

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
        for dec in [d.decoder for d in self.drones] + [self.peer_decoder]:
            for k, v in dec.rejected.items():
                rej[k] = rej.get(k, 0) + v
        out["rejected"] = rej
        out["rejected_payloads"] = dict(sorted(self.auth.rejected.items()))
        if self.gossip is not None:
            out["link_peer"] = self.gossip.finish()
        out["cpu_total_s"] = time.process_time()
        out["drones"] = len(self.requested)
        tmp = f"{self.stats_path}.tmp"
        with open(tmp, "w") as f:
            json.dump(out, f)
        os.replace(tmp, self.stats_path)
