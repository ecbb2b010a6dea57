"""The link model: which map messages arrive, and when.  Pure and seeded (no I/O, no clock).

Three directions carry the pheromone map (a drone's own sensors and its body are physics, not radio, so
observations of the drone's surroundings and its actions are never degraded):

- ``up``   drone -> world: the drone's map report of a tick (its cell and the burning cells it detected),
           from which the world adds the drone's deposits to the shared map (EMBER_FIRE_DETECTION);
- ``down`` world -> drone: the 5x5 rho patches of the shared map around the drone (EMBER_OBSERVATION);
- ``peer`` drone -> drone: gossip of map reports between drones in range (EMBER_MAP_GOSSIP).

Per direction a message is lost with probability ``1 - (1 - loss) * (1 - smoke) ** k`` (``k`` burning
cells on the line of sight), is late by ``latency`` ticks plus a uniform integer jitter in
``[-jitter, +jitter]`` (never below 0), and is not sent at all when its sender is out of ``range`` or has
used up its ``bandwidth`` (messages per tick per drone).  For up and down, range is to the base or to
the nearest relay: a drone within range that itself has a link.  Every draw is a counter-based hash of
(episode seed, direction, tick, sender, receiver, serial), so the in-process simulator and the
distributed adapters drop exactly the same messages.  Messages are not retried (best effort, like UDP).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import lru_cache

import numpy as np

from core.counter_rng import STREAM_LINK, uniform
from protocol import specs

DIRECTIONS = ("up", "down", "peer")
BASE = -1  # the parent id of a drone linked straight to the base


@dataclass(frozen=True)
class LinkParams:
    """One direction of the link (see the module docstring); the defaults are a perfect link."""

    loss: float = 0.0
    latency: int = 0
    jitter: int = 0
    bandwidth: int = 0  # 0 = unlimited
    range: float = 0.0  # cells, 0 = unlimited
    smoke: float = 0.0

    @property
    def ideal(self) -> bool:
        return self == LinkParams()

    def loss_probability(self, smoke_cells: np.ndarray | int = 0) -> np.ndarray:
        return 1.0 - (1.0 - self.loss) * (1.0 - self.smoke) ** np.asarray(smoke_cells, dtype=np.float64)


def direction_params(link_cfg, direction: str) -> LinkParams:
    """The LinkParams of one direction from the ``[link]`` config: its keys, then ``[link.<direction>]``."""
    if direction not in DIRECTIONS:
        raise ValueError(f"link direction must be one of {DIRECTIONS}, not {direction!r}")
    values = {f.name: getattr(link_cfg, f.name) for f in fields(LinkParams)}
    values.update(getattr(link_cfg, direction))
    return LinkParams(**values)


def draw(params: LinkParams, seed: int, direction: str, tick: int, sender: np.ndarray, receiver: np.ndarray,
         serial: np.ndarray | int = 0, smoke_cells: np.ndarray | int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(delivered, delay) of messages sent at ``tick``: delivered (M,) bool, delay (M,) int64 ticks.

    ``sender``/``receiver`` are drone ids (0 for the world), ``serial`` tells apart several messages
    of one sender to one receiver in a tick.  Range and bandwidth are the caller's (they decide what is
    sent at all); this draws loss (with smoke) and latency for what was sent.
    """
    sender, receiver = np.asarray(sender, dtype=np.int64), np.asarray(receiver, dtype=np.int64)
    d = DIRECTIONS.index(direction)
    u_loss = uniform(seed, STREAM_LINK, d, tick, sender, receiver, serial, 0)
    delivered = u_loss >= params.loss_probability(smoke_cells)
    delay = np.full(np.broadcast(sender, receiver, np.asarray(serial), np.asarray(smoke_cells)).shape,
                    params.latency, dtype=np.int64)
    if params.jitter > 0:
        u_jit = uniform(seed, STREAM_LINK, d, tick, sender, receiver, serial, 1)
        delay = delay + np.floor(u_jit * (2 * params.jitter + 1)).astype(np.int64) - params.jitter
        np.maximum(delay, 0, out=delay)
    return np.broadcast_to(delivered, delay.shape).copy(), delay


def smoke_on_line(cells: np.ndarray, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray,
                  y1: np.ndarray, burning: int) -> np.ndarray:
    """(M,) burning cells on the straight lines (x0, y0) -> (x1, y1), both ends included.

    The line visits one cell per step of its longer axis (a DDA line), so no cell counts twice.
    """
    x0, y0, x1, y1 = (np.asarray(a, dtype=np.float64).reshape(-1) for a in (x0, y0, x1, y1))
    if x0.size == 0:
        return np.zeros(0, dtype=np.int64)
    steps = np.maximum(np.abs(x1 - x0), np.abs(y1 - y0)).astype(np.int64)
    k = int(steps.max()) + 1
    t = np.arange(k)[None, :] / np.maximum(steps, 1)[:, None]
    on = np.arange(k)[None, :] <= steps[:, None]
    n = cells.shape[0]
    xs = np.clip(np.rint(x0[:, None] + t * (x1 - x0)[:, None]), 0, n - 1).astype(np.int64)
    ys = np.clip(np.rint(y0[:, None] + t * (y1 - y0)[:, None]), 0, n - 1).astype(np.int64)
    return ((cells[ys, xs] == burning) & on).sum(axis=1)


def base_links(x: np.ndarray, y: np.ndarray, alive: np.ndarray, base_x: float, base_y: float,
               radio_range: float) -> np.ndarray:
    """(D,) parent of each drone on its way to the base: BASE, another drone's index, or -2 (no link).

    A drone within ``radio_range`` of the base links straight to it; otherwise through the nearest drone
    in range that itself has a link (breadth first, so relays are the fewest hops).  Range 0 = unlimited.
    """
    nd = x.shape[0]
    parent = np.full(nd, -2, dtype=np.int64)
    if radio_range <= 0:
        parent[alive] = BASE
        return parent
    px, py = x.astype(np.float64), y.astype(np.float64)
    r2 = radio_range * radio_range
    linked = alive & ((px - base_x) ** 2 + (py - base_y) ** 2 <= r2)
    parent[linked] = BASE
    d2 = (px[:, None] - px[None, :]) ** 2 + (py[:, None] - py[None, :]) ** 2
    frontier = linked.copy()
    while frontier.any():
        cand = alive & (parent == -2)
        near = np.where((d2 <= r2) & frontier[None, :] & cand[:, None], d2, np.inf)
        best = near.argmin(axis=1)
        new = cand & np.isfinite(near[np.arange(nd), best])
        parent[new] = best[new]
        frontier = new
    return parent


def link_points(parent: np.ndarray, x: np.ndarray, y: np.ndarray, base_x: float,
                base_y: float) -> tuple[np.ndarray, np.ndarray]:
    """Where each drone's first hop ends (its relay or the base): the far end of its line of sight."""
    relay = parent >= 0
    lx = np.where(relay, x[np.maximum(parent, 0)], base_x)
    ly = np.where(relay, y[np.maximum(parent, 0)], base_y)
    return lx, ly


MAVLINK2_OVERHEAD = 12  # header 10 + checksum 2
MAVLINK2_SIGNATURE = 13


@lru_cache(maxsize=8)
def frame_bytes(direction: str, signed: bool = False) -> int:
    """Bytes of one map message of ``direction`` on the wire: the MAVLink 2 frame of its message (the spec whose
    ``link`` is that direction, protocol.specs) at full payload length (MAVLink 2 trims trailing zero bytes, so
    real frames may be shorter)."""
    from protocol.codec import layout  # the generated dialect: imported only when bytes are counted

    return layout(specs.by_link(direction).msgid).size + MAVLINK2_OVERHEAD + (MAVLINK2_SIGNATURE if signed else 0)


@dataclass
class LinkStats:
    """What one direction carried: sent = delivered + dropped + in_flight; late counts delivered messages
    that arrived one tick or more after they were sent; out_of_range and over_bandwidth are messages a
    drone had to send but could not (also in dropped)."""

    sent: int = 0
    delivered: int = 0
    dropped: int = 0
    late: int = 0
    bytes: int = 0
    out_of_range: int = 0
    over_bandwidth: int = 0
    in_flight: int = 0
    ticks: int = 0
    drones: int = 0
    delays: dict = field(default_factory=dict)  # delay in ticks -> delivered messages

    def add_delay(self, delay: int, count: int = 1) -> None:
        self.delays[delay] = self.delays.get(delay, 0) + count

    def add_delays(self, delay: np.ndarray) -> None:
        values, counts = np.unique(delay, return_counts=True)
        for v, c in zip(values.tolist(), counts.tolist(), strict=True):
            self.add_delay(v, c)

    def to_dict(self) -> dict:
        per = max(self.ticks * self.drones, 1)
        return {
            "sent": self.sent, "delivered": self.delivered, "dropped": self.dropped, "late": self.late,
            "bytes": self.bytes, "out_of_range": self.out_of_range, "over_bandwidth": self.over_bandwidth,
            "in_flight": self.in_flight,
            "delivered_fraction": self.delivered / self.sent if self.sent else None,
            "messages_per_drone_tick": self.sent / per, "bytes_per_drone_tick": self.bytes / per,
            "delay_ticks": {str(k): v for k, v in sorted(self.delays.items())},
        }


def merge_stats(records: list[dict]) -> dict:
    """Sum the per-direction link objects of several episodes (fractions and rates recomputed)."""
    out = {}
    for direction in DIRECTIONS:
        parts = [r[direction] for r in records if direction in r]
        if not parts:
            continue
        keys = ("sent", "delivered", "dropped", "late", "bytes", "out_of_range", "over_bandwidth", "in_flight")
        total = {k: sum(p[k] for p in parts) for k in keys}
        total["delivered_fraction"] = total["delivered"] / total["sent"] if total["sent"] else None
        n = len(parts)
        total["messages_per_drone_tick"] = sum(p["messages_per_drone_tick"] for p in parts) / n
        total["bytes_per_drone_tick"] = sum(p["bytes_per_drone_tick"] for p in parts) / n
        delays: dict = {}
        for p in parts:
            for k, v in p["delay_ticks"].items():
                delays[k] = delays.get(k, 0) + v
        total["delay_ticks"] = dict(sorted(delays.items(), key=lambda kv: int(kv[0])))
        out[direction] = total
    return out
