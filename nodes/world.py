"""The world node of a distributed mission: the pure core (init_state / observe / step) behind Zenoh.

One process owns the grids, the drone bodies, occupancy and rewards.  Drone processes join through the
``world/join`` queryable (EMBER_JOIN_REQUEST -> EMBER_JOIN_REPLY), fetch the resolved config from the
``world/config`` queryable (JSON) and fly by EMBER_OBSERVATION (down) / EMBER_ACTION (up).  Each tick:

1. apply membership changes (joins that became ready, drones whose liveliness token vanished);
2. publish every live drone's observation on its down key;
3. collect actions: ``lockstep`` waits for every live drone's action for this tick up to ``deadline_ms``
   (a drone silent past the deadline holds position, counted in ``missed_actions``); ``realtime`` ticks
   at ``hz`` and takes what arrived in time (late actions are dropped and counted);
4. the tick engine of ``emberswarm sim`` (world.engine: map link, step, metrics), with steps 2-3 as its
   act stage;
5. publish the tick's world events (EMBER_PAYLOAD_DROP per drop, EMBER_FIRE_DETECTION when a drone starts
   to see fire), EMBER_TICK, a JSON status and (every ``snapshot_every`` ticks) a grid snapshot.

The node owns its Zenoh runtime, publishers and subscribers and composes the pure parts: the tick engine
(world.engine) and the membership bookkeeping (world.membership).  Every received frame goes through
:class:`protocol.codec.Decoder`; rejections are counted per reason and never raise.  Zenoh calls the
``_on_*`` callbacks from its threads; they and the loop share the slots, the actions being collected and
the statistics under ``self.lock`` / ``self.cv``.  A drone counts as *ready* once its first valid frame
(the agent's HEARTBEAT, sent after it subscribed to its down key) arrives, so no observation is published
into the void.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import zenoh

from core.actions import MODE_LOST, Actions
from core.config import Config
from core.counter_rng import episode_seed
from core.observation import Observations, quantise_field
from protocol import constants as C
from protocol import gcs, keys, messages, payloads, world_config
from protocol.codec import Decoder, Encoder
from protocol.envelope import PayloadAuth
from protocol.errors import ProtocolError
from protocol.observation_codec import action_from_fields, encode_observations, pack_masks
from protocol.runtime import Runtime
from protocol.signing import SigningKey
from world.commands import apply_command
from world.engine import Engine
from world.episode import final_arrays, results_record
from world.membership import Slot, Stats, action_refusal, admit, reset_body
from world.state import WorldState
from world.step import StepEvents

UP_ALLOWED = frozenset({C.MSG_ACTION, 0})  # EMBER_ACTION, HEARTBEAT (msgid 0)
SNAPSHOT_EVERY = 10  # a grid snapshot every this many ticks (`emberswarm world --snapshot-every`)
COMMAND_ALLOWED = frozenset({messages.M.MAVLINK_MSG_ID_COMMAND_LONG, messages.M.MAVLINK_MSG_ID_COMMAND_INT,
                             messages.M.MAVLINK_MSG_ID_SET_MODE})


class WorldNode:
    """The world process: membership, the tick engine with the Zenoh act stage, world events, results."""

    def __init__(self, cfg: Config, algo: str, *, mission: str = "default", mode: str = "peer",
                 connect=(), listen=(), sync: str = "lockstep", hz: float = 10.0, deadline_ms: float = 1000.0,
                 start_timeout: float = 120.0, out: str | Path | None = None, snapshot_every: int = SNAPSHOT_EVERY,
                 join_timeout: float = 10.0, lease_ms: int | None = None, linger_s: float = 0.5,
                 log=None) -> None:
        if sync not in ("lockstep", "realtime"):
            raise ValueError(f"sync must be lockstep or realtime, not {sync!r}")
        keys.check_mission(mission)
        self.cfg, self.algo, self.mission = cfg, algo, mission
        self.mode, self.connect, self.listen, self.lease_ms = mode, list(connect), list(listen), lease_ms
        self.sync, self.hz, self.deadline_s = sync, float(hz), float(deadline_ms) / 1000.0
        self.start_timeout, self.join_timeout = float(start_timeout), float(join_timeout)
        self.out = Path(out) if out else None
        self.snapshot_every, self.linger_s = int(snapshot_every), float(linger_s)
        self.log = log or (lambda msg: print(f"[world] {msg}", flush=True))
        self.n = cfg.drones.count
        self.seed = episode_seed(cfg.world.seed, 0)
        self.lock = threading.Lock()
        self.cv = threading.Condition(self.lock)
        self.slots: dict[int, Slot] = {}
        self.lost_events: list[int] = []
        # Mission secret from EMBERSWARM_SIGNING_KEY / _FILE; None leaves MAVLink signing off.
        self.signing_key = SigningKey.from_env()
        self.decoder = Decoder(signing_key=self.signing_key)
        # the same key seals the world's payloads (status, snapshots, config replies): protocol.envelope
        self.auth = PayloadAuth(self.signing_key)
        self.sealer = self.auth.sealer(C.SYSID_WORLD)
        self.stats = Stats()
        self.started = False
        self.current_tick: int | None = None  # tick whose actions are being collected
        self.expected: set[int] = set()
        self.actions: dict[int, tuple[int, bool]] = {}
        self.tick = 0
        self.stop_flag = threading.Event()
        self.enc_world = Encoder(C.SYSID_WORLD, C.COMP_SERVICE, signing_key=self.signing_key)
        self.enc_vehicle = {i: Encoder(i, C.COMP_VEHICLE, signing_key=self.signing_key) for i in range(1, self.n + 1)}
        self.state: WorldState | None = None  # the engine's world, for the Zenoh callbacks
        self.down: dict = {}  # drone id -> its down-key publisher
        self.next_time = 0.0  # realtime: when the current tick's actions are due
        self.detecting = np.zeros(self.n, dtype=bool)  # drones that saw fire last tick (EMBER_FIRE_DETECTION)
        self.pending_commands: list = []  # protocol.gcs.COMMAND_TYPES from ground stations, for the next tick
        self.commands: list[dict] = []  # the applied ones: {"tick", "drone", "command"} (DIR/commands.jsonl)

    # ------------------------------------------------------------------ inbound (Zenoh threads)
    def _reject(self, reason: str) -> None:
        self.stats.rejected[reason] += 1

    def _on_up(self, sample) -> None:
        data = sample.payload.to_bytes()
        with self.cv:
            self.stats.messages_in += 1
            self.stats.bytes_in += len(data)
            self.stats.drone_messages += 1
            self.stats.drone_bytes += len(data)
            try:
                info = keys.parse(str(sample.key_expr))
            except ProtocolError:
                self._reject("bad_key")
                return
            drone = info.id
            try:
                msgid, _, fields = self.decoder.decode_fields(data, expected_sysid=drone,
                                                              expected_compid=C.COMP_AGENT, allowed=UP_ALLOWED)
            except ProtocolError:
                return  # counted in decoder.rejected
            slot = self.slots.get(drone)
            if slot is None:
                self._reject("unknown_id")
                return
            if not slot.ready:
                slot.ready = True
                self.cv.notify_all()
            if msgid != C.MSG_ACTION:
                return
            act = action_from_fields(drone, fields)
            why = action_refusal(self.current_tick, self.tick, act.tick, drone, self.expected, self.actions)
            if why is not None:
                self.stats.late_actions += why == "stale_tick"
                self._reject(why)
                return
            self.actions[drone] = (act.move, act.drop)
            slot.policy_version = act.policy_version
            self.stats.policy_version_max = max(self.stats.policy_version_max, act.policy_version)
            if self._all_actions_in():
                self.cv.notify_all()

    def _all_actions_in(self) -> bool:
        """Every expected drone's action has come (the length first: a subset test on every action is
        quadratic in the drones a tick)."""
        return len(self.actions) >= len(self.expected) and self.expected.issubset(self.actions)

    def _on_command(self, sample) -> None:
        data = sample.payload.to_bytes()
        try:
            msg = self.decoder.decode(data, allowed=COMMAND_ALLOWED)
        except ProtocolError:
            return  # counted in decoder.rejected
        if gcs.command_name(msg) is None:
            self._reject("unsupported_command")
            return
        with self.lock:
            self.pending_commands.append(msg)

    def _on_alive(self, sample) -> None:
        try:
            info = keys.parse(str(sample.key_expr))
        except ProtocolError:
            return
        if info.kind != keys.ALIVE_DRONE:
            return
        with self.cv:
            slot = self.slots.get(info.id)
            if slot is None:
                return
            if sample.kind == zenoh.SampleKind.PUT:
                return
            del self.slots[info.id]
            self.expected.discard(info.id)
            self.lost_events.append(info.id)
            self.cv.notify_all()

    def _on_join(self, query) -> None:
        raw = query.payload.to_bytes() if query.payload is not None else b""
        with self.lock:
            msg = self.decoder.try_decode(raw, allowed={C.MSG_JOIN_REQUEST})
            if msg is None:
                return
            drone, status = admit(self.slots, self.n, version=msg.protocol_version, role=msg.role,
                                  requested=int(msg.requested_id))
            if drone:
                self.slots[drone] = Slot(time.monotonic())
                self.stats.joins += 1
            reply = messages.join_reply_frame(self.enc_world, msg.nonce, self.tick, self.cfg.world.grid, drone,
                                              status, len(self.slots))
        query.reply(query.key_expr, reply)
        if drone:
            name = msg.name.decode("ascii", "replace") if isinstance(msg.name, bytes) else str(msg.name)
            self.log(f"drone {drone} joined ({name.rstrip(chr(0))})")

    def config_json(self) -> bytes:
        return json.dumps({
            "protocol_version": C.PROTOCOL_VERSION, "mission": self.mission, "algo": self.algo,
            "config": self.cfg.to_dict(), "seed": self.cfg.world.seed, "episode_seed": self.seed,
            "sync": self.sync, "deadline_ms": self.deadline_s * 1000.0, "drones": self.n,
            "ticks": self.cfg.world.ticks, "tick": self.tick,
        }).encode()

    def _on_config(self, query) -> None:
        request = query.payload.to_bytes() if query.payload is not None else None
        query.reply(query.key_expr, world_config.seal_reply(self.sealer, str(query.key_expr), request,
                                                            self.config_json()))

    # ------------------------------------------------------------------ outbound (the loop's thread)
    def _put(self, pub, data: bytes) -> None:
        pub.put(data)
        self.stats.messages_out += 1
        self.stats.bytes_out += len(data)

    def _put_sealed(self, pub, key: str, payload: bytes) -> None:
        """A payload (not a MAVLink frame) on ``key``: in its envelope when the mission signs."""
        self._put(pub, self.sealer.seal(key, payload))

    def _send_events(self, state: WorldState, events: StepEvents, events_pub) -> None:
        """World events on world/events, each from the drone it is about: EMBER_PAYLOAD_DROP for every drop,
        EMBER_FIRE_DETECTION in the tick a drone starts to see fire."""
        t, d = events.tick, self.cfg.drones
        for i in np.flatnonzero(events.dropped).tolist():
            self._put(events_pub, messages.payload_drop_frame(
                self.enc_vehicle[i + 1], t, int(state.x[i]), int(state.y[i]), d.suppress_radius,
                int(state.payload[i]), min(int(events.put_out_by[i]), 0xFFFF)))
        r = events.reports
        starts = events.detected[r.drone] & ~self.detecting[r.drone]
        if starts.any():
            rows = np.flatnonzero(starts)
            for k, bits in zip(rows.tolist(), pack_masks(r.burning[rows]), strict=True):
                self._put(events_pub, messages.fire_detection_frame(
                    self.enc_vehicle[int(r.drone[k]) + 1], t, int(r.x[k]), int(r.y[k]), bits, d.detect_radius))
        self.detecting = events.detected.copy()

    def _act(self, obs: Observations) -> Actions:
        """The act stage of the tick engine over Zenoh: every live drone's observation out on its down key,
        then its action back (lockstep: all of them, up to the deadline; realtime: what came by the tick's
        time).  A drone whose action did not come holds position."""
        live = obs.drone_id.tolist()
        with self.lock:
            self.current_tick = obs.tick
            self.expected = set(live)
            self.actions = {}
        if live:
            for d, fr in zip(live, encode_observations(obs, self.enc_vehicle), strict=True):
                self._put(self.down[d], fr)
                self.stats.drone_messages += 1
                self.stats.drone_bytes += len(fr)
        self.next_time += 1.0 / self.hz if self.hz > 0 else 0.0
        with self.cv:
            if self.sync == "lockstep":
                deadline = time.monotonic() + self.deadline_s
                while not self._all_actions_in():
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self.cv.wait(left)
            else:
                while True:
                    left = self.next_time - time.monotonic()
                    if left <= 0:
                        break
                    self.cv.wait(left)
            got = dict(self.actions)
            expected = set(self.expected)
            self.current_tick = None
        self.stats.missed_actions += len(expected - set(got))
        actions = Actions.stay(self.n)
        alive = self.state.alive
        for d, (move, drop) in got.items():  # in range: checked once, where it entered (Decoder.decode_fields)
            if alive[d - 1]:
                actions.move[d - 1] = move
                actions.drop[d - 1] = drop
        return actions

    def _snapshot(self, state: WorldState) -> bytes:
        alive = np.flatnonzero(state.alive)
        boxes = state.field_boxes if state.field_boxes is not None else (None, None)
        return payloads.encode_snapshot(payloads.Snapshot(
            state.tick, state.grid, state.cells, quantise_field(state.rho_fire, boxes[0]),
            quantise_field(state.rho_cov, boxes[1]), state.seen,
            (alive + 1).astype(np.int64), np.stack([state.x[alive], state.y[alive]], axis=1)))

    # ------------------------------------------------------------------ commands (main thread)
    def _apply_commands(self, state: WorldState, events_pub) -> None:
        """The ground stations' commands received since the last tick, each answered with a COMMAND_ACK
        from the drone it was for (and a STATUSTEXT naming why, when denied) on world/events."""
        with self.lock:
            pending, self.pending_commands = self.pending_commands, []
        for msg in pending:
            name = gcs.command_name(msg)
            for drone in gcs.targets(msg, np.flatnonzero(state.alive) + 1):  # target system 0: every live drone
                self._apply_command(state, events_pub, msg, int(drone), name)

    def _apply_command(self, state: WorldState, events_pub, msg, drone: int, name: str) -> None:
        why = apply_command(state, drone, name)
        enc = self.enc_vehicle.get(drone, self.enc_world)
        result = messages.M.MAV_RESULT_ACCEPTED if why is None else messages.M.MAV_RESULT_DENIED
        self._put(events_pub, messages.command_ack_frame(enc, msg, result))
        if why is None:
            self.commands.append({"tick": int(state.tick), "drone": drone, "command": name})
            self.log(f"tick {state.tick}: drone {drone} {name} (from system {msg.get_srcSystem()})")
        else:
            self._put(events_pub, messages.statustext_frame(enc, f"{name} denied: {why}"[:50],
                                                            messages.M.MAV_SEVERITY_WARNING))

    # ------------------------------------------------------------------ membership (main thread)
    def _apply_membership(self, state: WorldState) -> None:
        now = time.monotonic()
        with self.lock:
            lost, self.lost_events = self.lost_events, []
            for drone, slot in list(self.slots.items()):
                if not slot.ready and now - slot.joined_at > self.join_timeout:
                    del self.slots[drone]
                    self.stats.join_timeouts += 1
                    self.log(f"drone {drone} joined but never sent a frame: slot freed")
                    lost.append(drone)
            ready = [d for d, s in self.slots.items() if s.ready and not s.applied]
            for d in ready:
                self.slots[d].applied = True
        for drone in lost:
            i = drone - 1
            if self.started and state.alive[i]:
                state.alive[i] = False
                state.mode[i] = MODE_LOST
                self.stats.lost.append({"drone": drone, "tick": int(state.tick)})
                self.log(f"drone {drone} lost at tick {state.tick}: cell freed")
        for drone in ready:
            if self.started and not state.alive[drone - 1]:
                reset_body(self.cfg, state, drone - 1)
                self.stats.rejoined.append({"drone": drone, "tick": int(state.tick)})
                self.log(f"drone {drone} (re)joined at tick {state.tick}: starts at the base")

    def _live(self, state: WorldState) -> list[int]:
        with self.lock:
            return [d for d in range(1, self.n + 1)
                    if state.alive[d - 1] and d in self.slots and self.slots[d].applied]

    def _wait_for_start(self, state: WorldState) -> None:
        deadline = time.monotonic() + self.start_timeout
        last_report = 0.0
        while not self.stop_flag.is_set():
            with self.cv:
                ready = sum(1 for s in self.slots.values() if s.ready)
                if ready >= self.n:
                    break
                now = time.monotonic()
                if now >= deadline:
                    break
                if now - last_report > 5:
                    self.log(f"waiting for drones: {ready}/{self.n} ready")
                    last_report = now
                self.cv.wait(min(0.2, deadline - now))
            self._apply_membership(state)
        self._apply_membership(state)
        with self.lock:
            present = {d for d, s in self.slots.items() if s.ready}
        for d in range(1, self.n + 1):
            if d not in present:
                state.alive[d - 1] = False
                state.mode[d - 1] = MODE_LOST
                self.stats.absent_at_start += 1
        self.log(f"starting with {len(present)} of {self.n} drones" + ("" if len(present) == self.n else
                                                                        " (start timeout)"))
        self.started = True

    # ------------------------------------------------------------------ the mission
    def run(self) -> dict:
        cfg = self.cfg
        # The tick engine of `emberswarm sim` (world.engine), with the map link applied here, where the map
        # messages cross this adapter: reports in from the drones, patches out in their observations.
        # In gossip mode the drone processes gossip among themselves (comms.gossip, through comms.peer) over
        # drone/<id>/peer.
        engine = Engine(cfg, self.seed, signed=self.signing_key is not None, peer=False)
        state = self.state = engine.state
        block = zenoh.CongestionControl.BLOCK
        m = self.mission
        with Runtime(self.mode, self.connect, self.listen, self.lease_ms) as rt:
            rt.subscriber(keys.drones_up(m), self._on_up)
            rt.declare_keys(keys.each(m, keys.DRONE_UP, self.n))  # each drone's actions routed cheaply
            rt.alive_subscriber(keys.alive_drones(m), self._on_alive)
            rt.subscriber(keys.world_command(m), self._on_command)
            events_pub = rt.publisher(keys.world_events(m))
            self.down = {i: rt.publisher(keys.drone_down(m, i), congestion_control=block)
                         for i in range(1, self.n + 1)}
            tick_pub = rt.publisher(keys.world_tick(m), congestion_control=block)
            status_key, snap_key = keys.world_status(m), keys.world_snapshot(m)
            status_pub, snap_pub = rt.publisher(status_key), rt.publisher(snap_key)
            rt.queryable(keys.world_join(m), self._on_join)
            rt.queryable(keys.world_config(m), self._on_config)
            rt.token(keys.alive_world(m))
            self.log(f"mission {m!r}: {self.n} drones, {cfg.world.ticks} ticks, grid {cfg.world.grid}, "
                     f"{self.sync}, listen={self.listen} connect={self.connect}")
            self._wait_for_start(state)
            self._put(tick_pub, messages.tick_frame(self.enc_world, 0, 0, 0, len(self._live(state)), C.TICK_RESET))
            tick_times: list[float] = []
            t_start = time.perf_counter()
            self.next_time = time.monotonic()
            drops_total = 0
            for t in range(cfg.world.ticks):
                if self.stop_flag.is_set():
                    break
                t0 = time.perf_counter()
                self._apply_membership(state)
                self._apply_commands(state, events_pub)
                live = self._live(state)
                self.tick = state.tick
                events = engine.tick(self._act, drones=np.asarray(live, dtype=np.int64) - 1).events
                state = self.state = engine.state
                self._send_events(state, events, events_pub)
                drops_total += events.drops
                self.tick = state.tick
                last = t == cfg.world.ticks - 1
                self._put(tick_pub, messages.tick_frame(
                    self.enc_world, state.tick, 0, int((time.perf_counter() - t_start) * 1000), len(live),
                    C.TICK_EPISODE_END if last else 0))
                elapsed = time.perf_counter() - t_start
                status = {"tick": state.tick, "ticks": cfg.world.ticks, "burning": events.burning,
                          "burned": int(state.ignited_total), "payload": drops_total,
                          "seen": engine.metrics.seen_fraction[-1], "drones": len(live),
                          "ticks_per_s": round((t + 1) / max(elapsed, 1e-9), 2),
                          "missed": self.stats.missed_actions, "late": self.stats.late_actions,
                          "rejected": self.rejected_total(), "lost": self.stats.lost_drones,
                          "policy_version": self._max_policy_version(), "end": last}
                self._put_sealed(status_pub, status_key, json.dumps(status).encode())
                if self.snapshot_every > 0 and (state.tick % self.snapshot_every == 0 or last):
                    self._put_sealed(snap_pub, snap_key, self._snapshot(state))
                tick_times.append(time.perf_counter() - t0)
            elapsed = time.perf_counter() - t_start
            time.sleep(self.linger_s)  # let the end-of-mission frames reach everyone
        return self._results(engine, tick_times, elapsed)

    def _max_policy_version(self) -> int:
        with self.lock:
            return max((s.policy_version for s in self.slots.values()), default=0)

    def rejected_total(self) -> int:
        return sum(self.decoder.rejected.values()) + sum(self.stats.rejected.values())

    def _results(self, engine: Engine, tick_times: list[float], elapsed: float) -> dict:
        record, state = engine.result(), engine.state
        ticks = max(len(tick_times), 1)
        rejected = Counter(self.decoder.rejected)
        rejected.update(self.stats.rejected)
        st = self.stats
        timing = {"ticks_per_s": len(tick_times) / max(elapsed, 1e-9),
                  "tick_ms_p50": float(np.percentile(tick_times, 50) * 1000) if tick_times else 0.0,
                  "tick_ms_p99": float(np.percentile(tick_times, 99) * 1000) if tick_times else 0.0}
        results = results_record(self.cfg, self.algo, [record], timing)
        results.update({
            "distributed": {
                "sync": self.sync, "mission": self.mission, "drones_configured": self.n,
                "drones_alive_at_end": int(state.alive.sum()), "missed_actions": st.missed_actions,
                "late_actions": st.late_actions, "rejected_frames": dict(sorted(rejected.items())),
                "rejected_total": int(sum(rejected.values())),
                # payloads refused by this process (`emberswarm run` adds its agents' and trainer's)
                "rejected_payloads": dict(sorted(self.auth.rejected.items())),
                "payloads_signed": self.auth.enabled, "lost_drones": st.lost_drones,
                "lost": list(st.lost), "rejoined": list(st.rejoined),
                "joins": st.joins, "rejoins": st.rejoins, "join_timeouts": st.join_timeouts,
                "absent_at_start": st.absent_at_start,
                "messages": {"out": st.messages_out, "in": st.messages_in,
                             "per_tick": (st.messages_out + st.messages_in) / ticks},
                "bytes": {"out": st.bytes_out, "in": st.bytes_in, "per_tick": (st.bytes_out + st.bytes_in) / ticks},
                "drone_traffic": {"messages_per_tick": st.drone_messages / ticks,
                                  "bytes_per_tick": st.drone_bytes / ticks,
                                  "bytes_per_drone_tick": st.drone_bytes / ticks / max(self.n, 1)},
                "policy_version_max": st.policy_version_max,
                "cpu_s": time.process_time(),
            },
            "commands": list(self.commands),
        })
        if self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            tmp = self.out / "summary.json.tmp"
            tmp.write_text(json.dumps(results, indent=1))
            os.replace(tmp, self.out / "summary.json")
            np.savez_compressed(self.out / "final.npz", **final_arrays(state))
            (self.out / "commands.jsonl").write_text("".join(json.dumps(c) + "\n" for c in self.commands))
        return results
