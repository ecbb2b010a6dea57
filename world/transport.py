"""The world server's transport: everything of a mission that crosses Zenoh, as the world sees it.

Inbound, on Zenoh's threads: join requests (the ``world/join`` queryable), the ``world/config``
queryable, liveliness of the drones, their frames on the up keys (HEARTBEAT makes a joined drone ready;
EMBER_ACTION is its answer to the tick being collected) and ground stations' COMMAND_LONG.  Outbound:
the observations of a tick and the collection of its actions (:meth:`WorldTransport._act`, the act
stage the tick engine is handed), the tick's world events and the grid snapshots.  Every received frame
goes through :class:`protocol.codec.Decoder`; rejections are counted per reason and never raise.
The loop that owns the world (membership, ticks, results) is world.server.WorldServer.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import zenoh

from core.actions import STAY, Actions
from core.observation import Observations
from protocol import constants as C
from protocol import gcs, keys, messages, payloads
from protocol.errors import ProtocolError
from protocol.observation_codec import decode_action, encode_observations, pack_masks
from world.state import WorldState
from world.step import StepEvents

UP_ALLOWED = frozenset({C.MSG_ACTION, 0})  # EMBER_ACTION, HEARTBEAT (msgid 0)
COMMAND_ALLOWED = frozenset({messages.M.MAVLINK_MSG_ID_COMMAND_LONG, messages.M.MAVLINK_MSG_ID_COMMAND_INT,
                             messages.M.MAVLINK_MSG_ID_SET_MODE})


@dataclass
class Slot:
    """A joined drone id (world index = id - 1)."""

    joined_at: float
    ready: bool = False
    applied: bool = False  # the main loop has put its body into the world
    policy_version: int = 0


@dataclass
class Stats:
    missed_actions: int = 0
    late_actions: int = 0
    joins: int = 0
    join_timeouts: int = 0
    absent_at_start: int = 0
    policy_version_max: int = 0
    messages_out: int = 0
    bytes_out: int = 0
    messages_in: int = 0
    bytes_in: int = 0
    drone_messages: int = 0  # observations out + frames on drone up keys in
    drone_bytes: int = 0
    rejected: Counter = field(default_factory=Counter)
    lost: list = field(default_factory=list)  # {"drone", "tick"} per loss, in order
    rejoined: list = field(default_factory=list)  # {"drone", "tick"} per return of a lost drone

    @property
    def lost_drones(self) -> int:
        return len(self.lost)

    @property
    def rejoins(self) -> int:
        return len(self.rejoined)


class WorldTransport:
    """The Zenoh side of the world server: its callbacks and what it sends.  The state they share with the
    loop (slots, the actions being collected, statistics) is set up by WorldServer.__init__ and guarded
    by ``self.lock`` / ``self.cv``."""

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
                msg = self.decoder.decode(data, expected_sysid=drone, expected_compid=C.COMP_AGENT,
                                          allowed=UP_ALLOWED)
            except ProtocolError:
                return  # counted in decoder.rejected
            slot = self.slots.get(drone)
            if slot is None:
                self._reject("unknown_id")
                return
            if not slot.ready:
                slot.ready = True
                self.cv.notify_all()
            if msg.get_msgId() != C.MSG_ACTION:
                return
            act = decode_action(msg)
            if self.current_tick is None:
                # between two ticks no action is due: one for a tick beyond the world's (self.tick) is
                # future, whenever it arrives; the rest are late
                if act.tick > self.tick:
                    self._reject("future_tick")
                    return
                self.stats.late_actions += 1
                self._reject("stale_tick")
                return
            if act.tick < self.current_tick:
                self.stats.late_actions += 1
                self._reject("stale_tick")
                return
            if act.tick > self.current_tick:
                self._reject("future_tick")
                return
            if drone not in self.expected:
                self._reject("unknown_id")
                return
            if drone in self.actions:
                self._reject("duplicate")
                return
            self.actions[drone] = (act.move, act.drop)
            slot.policy_version = act.policy_version
            self.stats.policy_version_max = max(self.stats.policy_version_max, act.policy_version)
            if self.expected.issubset(self.actions):
                self.cv.notify_all()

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
            drone, status = 0, C.JOIN_OK
            if msg.protocol_version != C.PROTOCOL_VERSION:
                status = C.JOIN_BAD_VERSION
            elif msg.role != C.ROLE_DRONE:
                status = C.JOIN_OK  # trainers and viewers are welcome, they fly nothing
            else:
                free = [i for i in range(1, self.n + 1) if i not in self.slots]
                req = int(msg.requested_id)
                if req:
                    if req > self.n or req in self.slots:
                        status = C.JOIN_ID_TAKEN  # (or outside this mission)
                    else:
                        drone = req
                elif free:
                    drone = free[0]
                else:
                    status = C.JOIN_FULL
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
        query.reply(query.key_expr, self.config_json())

    # ------------------------------------------------------------------ outbound (the loop's thread)
    def _put(self, pub, data: bytes) -> None:
        pub.put(data)
        self.stats.messages_out += 1
        self.stats.bytes_out += len(data)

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
                while not self.expected.issubset(self.actions):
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
        for d, (move, drop) in got.items():
            if alive[d - 1]:
                actions.move[d - 1] = move if move <= STAY else STAY
                actions.drop[d - 1] = drop
        return actions

    def _snapshot(self, state: WorldState) -> bytes:
        alive = np.flatnonzero(state.alive)
        return payloads.encode_snapshot(payloads.Snapshot(
            state.tick, state.grid, state.cells, state.rho_fire, state.rho_cov, state.seen,
            (alive + 1).astype(np.int64), np.stack([state.x[alive], state.y[alive]], axis=1)))
