"""The world server of a distributed mission: the pure core (init_state / observe / step) behind Zenoh.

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

This file is the loop; steps 2, 3 and 5 and every Zenoh callback are its transport (world.transport).
A drone counts as *ready* once its first valid frame (the agent's HEARTBEAT, sent after it subscribed to
its down key) arrives, so no observation is published into the void.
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

from core.actions import MODE_LOST, MODE_SEARCH
from core.config import Config
from core.counter_rng import episode_seed
from protocol import constants as C
from protocol import gcs, keys, messages
from protocol.codec import Decoder, Encoder
from protocol.runtime import Runtime
from protocol.signing import SigningKey
from world.commands import apply_command
from world.engine import Engine
from world.episode import results_record, save_state
from world.state import WorldState, base_cells
from world.transport import Slot, Stats, WorldTransport


class WorldServer(WorldTransport):
    """The loop of a distributed mission: membership, the tick engine with the Zenoh act stage, results."""

    def __init__(self, cfg: Config, algo: str, *, mission: str = "default", mode: str = "peer",
                 connect=(), listen=(), sync: str = "lockstep", hz: float = 10.0, deadline_ms: float = 1000.0,
                 start_timeout: float = 120.0, out: str | Path | None = None, snapshot_every: int = 10,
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
                self._reset_body(state, drone - 1)
                self.stats.rejoined.append({"drone": drone, "tick": int(state.tick)})
                self.log(f"drone {drone} (re)joined at tick {state.tick}: starts at the base")

    def _reset_body(self, state: WorldState, i: int) -> None:
        bx, by = base_cells(self.cfg)
        taken = {(int(x), int(y)) for x, y, a in zip(state.x, state.y, state.alive, strict=True) if a}
        cell = next(((int(x), int(y)) for x, y in zip(bx, by, strict=True) if (int(x), int(y)) not in taken),
                    (int(bx[0]), int(by[0])))
        state.x[i], state.y[i] = cell
        state.payload[i] = self.cfg.drones.payload
        state.battery[i] = 1.0
        state.cooldown[i] = 0
        state.mode[i] = MODE_SEARCH
        state.reward[i] = 0.0
        state.alive[i] = True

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
        # In gossip mode the drone processes gossip among themselves (agent.gossip) over drone/<id>/peer.
        engine = Engine(cfg, self.seed, signed=self.signing_key is not None, peer=False)
        state = self.state = engine.state
        block = zenoh.CongestionControl.BLOCK
        m = self.mission
        with Runtime(self.mode, self.connect, self.listen, self.lease_ms) as rt:
            rt.subscriber(keys.drones_up(m), self._on_up)
            rt.alive_subscriber(keys.alive_drones(m), self._on_alive)
            rt.subscriber(keys.world_command(m), self._on_command)
            events_pub = rt.publisher(keys.world_events(m))
            self.down = {i: rt.publisher(keys.drone_down(m, i), congestion_control=block)
                         for i in range(1, self.n + 1)}
            tick_pub = rt.publisher(keys.world_tick(m), congestion_control=block)
            status_pub = rt.publisher(keys.world_status(m))
            snap_pub = rt.publisher(keys.world_snapshot(m))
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
                self._put(status_pub, json.dumps(status).encode())
                if self.snapshot_every > 0 and (state.tick % self.snapshot_every == 0 or last):
                    self._put(snap_pub, self._snapshot(state))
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
                "rejected_total": int(sum(rejected.values())), "lost_drones": st.lost_drones,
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
            save_state(self.out / "final.npz", state)
            (self.out / "commands.jsonl").write_text("".join(json.dumps(c) + "\n" for c in self.commands))
        return results
