"""Who flies in a distributed mission, as pure bookkeeping: slots, joins, the actions of a tick, bodies.

The world node (nodes.world.WorldNode) calls these from its Zenoh callbacks and its loop, under its own
lock; nothing here knows a transport, a thread or a clock (times come in as arguments).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from core.actions import MODE_SEARCH
from core.config import Config
from protocol import constants as C

from .state import WorldState, base_cells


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


def admit(slots: dict[int, Slot], n: int, *, version: int, role: int, requested: int) -> tuple[int, int]:
    """The answer to a join request: ``(drone id or 0, JOIN_* status)``.  Trainers and viewers are welcome
    and fly nothing; a drone gets the id it asked for when free, else the lowest free one."""
    if version != C.PROTOCOL_VERSION:
        return 0, C.JOIN_BAD_VERSION
    if role != C.ROLE_DRONE:
        return 0, C.JOIN_OK
    if requested:
        if requested > n or requested in slots:
            return 0, C.JOIN_ID_TAKEN  # (or outside this mission)
        return requested, C.JOIN_OK
    free = [i for i in range(1, n + 1) if i not in slots]
    return (free[0], C.JOIN_OK) if free else (0, C.JOIN_FULL)


def action_refusal(collecting: int | None, world_tick: int, act_tick: int, drone: int, expected: set[int],
                   actions: dict) -> str | None:
    """Why an EMBER_ACTION for ``act_tick`` from ``drone`` is not taken, or None when it is.  ``collecting`` is
    the tick whose actions are being collected (None between two ticks, when an action for a tick beyond the
    world's is future whenever it arrives, and the rest are late)."""
    if collecting is None:
        return "future_tick" if act_tick > world_tick else "stale_tick"
    if act_tick < collecting:
        return "stale_tick"
    if act_tick > collecting:
        return "future_tick"
    if drone not in expected:
        return "unknown_id"
    if drone in actions:
        return "duplicate"
    return None


def reset_body(cfg: Config, state: WorldState, i: int) -> None:
    """Drone index ``i`` (re)joins: a fresh body on the first free base cell."""
    bx, by = base_cells(cfg)
    taken = {(int(x), int(y)) for x, y, a in zip(state.x, state.y, state.alive, strict=True) if a}
    cell = next(((int(x), int(y)) for x, y in zip(bx, by, strict=True) if (int(x), int(y)) not in taken),
                (int(bx[0]), int(by[0])))
    state.x[i], state.y[i] = cell
    state.payload[i] = cfg.drones.payload
    state.battery[i] = 1.0
    state.cooldown[i] = 0
    state.mode[i] = MODE_SEARCH
    state.reward[i] = 0.0
    state.alive[i] = True
