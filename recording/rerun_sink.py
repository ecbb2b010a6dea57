"""The one Rerun sink of ``emberswarm view`` (live, from Zenoh) and ``emberswarm replay`` (from an MCAP file).

Both feed :meth:`RerunSink.handle` with wire samples ``(key, payload, receive time)``; only the source
differs.  Entities (timeline ``tick``, plus ``time`` = receive time):

* ``world/fire``       SegmentationImage of the cell states, AnnotationContext legend (empty, vegetation,
                       burning, burned); north up, one pixel per cell
* ``world/rho_fire``, ``world/rho_cov``  DepthImage heat maps (meter = 1000 steps = 1 pheromone unit)
* ``world/seen``       SegmentationImage (0 unseen, 1 seen)
* ``world/drones``     Points2D at the cell centres, class id = mode (search, suppress, return, lost link),
                       label = drone id; ``world/trails`` LineStrips2D of the last ``trail`` positions
* ``metrics/burned``, ``metrics/payload_used``, ``metrics/seen_pct``, ``metrics/tick_rate``,
  ``metrics/dropped/*``  Scalars
* ``events``           TextLog of STATUSTEXT, payload drops, fire detections and rejected frames
"""

from __future__ import annotations

from collections import deque

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from core.actions import MODE_NAMES
from core.cells import CELL_NAMES

from .foxglove_views import CELL_COLORS, MODE_COLORS, heat_range
from .wire import (
    DroneUpdate,
    EventUpdate,
    Rejected,
    SnapshotUpdate,
    StatusUpdate,
    TickUpdate,
    WireDecoder,
)

APP_ID = "emberswarm"
TIMELINE = "tick"
METRICS = {
    "burned": ("burned cells", (200, 80, 40)),
    "payload_used": ("payload used (balls)", (60, 160, 255)),
    "seen_pct": ("seen %", (120, 200, 120)),
    "tick_rate": ("ticks per second", (220, 220, 220)),
    "dropped/viewer": ("dropped by viewer", (255, 60, 60)),
    "dropped/rejected": ("rejected frames", (255, 160, 0)),
    "dropped/world_missed": ("world: missed actions", (200, 120, 255)),
}
_LEVELS = {0: "CRITICAL", 1: "CRITICAL", 2: "CRITICAL", 3: "ERROR", 4: "WARN", 5: "INFO", 6: "INFO", 7: "DEBUG"}


def blueprint() -> rrb.Blueprint:
    """First screen: fire map with drones (left), heat maps (middle), time series and events (right)."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="fire and drones", origin="world",
                              contents=["world/fire", "world/drones", "world/trails"]),
            rrb.Vertical(
                rrb.Spatial2DView(name="rho_fire", origin="world", contents=["world/rho_fire", "world/drones"]),
                rrb.Spatial2DView(name="rho_cov", origin="world", contents=["world/rho_cov", "world/drones"]),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="burned cells", origin="metrics/burned"),
                rrb.TimeSeriesView(name="payload used", origin="metrics/payload_used"),
                rrb.TimeSeriesView(name="seen %", origin="metrics/seen_pct"),
                rrb.TimeSeriesView(name="ticks / s", origin="metrics/tick_rate"),
                rrb.TimeSeriesView(name="dropped", origin="metrics/dropped"),
                rrb.TextLogView(name="events", origin="events"),
            ),
            column_shares=[2.2, 1.0, 1.3],
        ),
        rrb.TimePanel(timeline=TIMELINE),
        collapse_panels=False,
    )


def new_recording(recording_id: str | None = None) -> rr.RecordingStream:
    return rr.RecordingStream(APP_ID, recording_id=recording_id)


def drone_radius(grid: int | None) -> float:
    """Drone marker radius in cells: 0.6 on small grids, grid / 100 on large ones (3 cells at 300 x 300),
    so that 50 drones stay visible when the whole grid is on screen."""
    return max(0.6, (grid or 0) / 100.0)


class RerunSink:
    """Log a mission's wire samples to a Rerun recording stream (use from one thread: set_time is per thread)."""

    def __init__(self, rec: rr.RecordingStream, trail: int = 12) -> None:
        self.rec = rec
        self.wire = WireDecoder()
        self.trail = trail
        self.dropped = 0  # samples the live source had to drop (set by the source)
        self.tick: int | None = None
        self._drones: dict[int, DroneUpdate] = {}
        self._trails: dict[int, deque] = {}
        self._drone_tick: int | None = None
        self._drones_logged = True  # False while a drone update waits to be logged with its tick's cloud
        self._counted_tick: int | None = None
        self._tick_times: deque = deque(maxlen=11)
        self._status_seen = False
        self._drops = 0
        self.grid: int | None = None
        self.end_seen = False
        self.logged_ticks = 0
        self._last_recv = 0
        self._setup()

    # ------------------------------------------------------------------ static parts
    def _setup(self) -> None:
        r = self.rec
        r.log("world/fire", rr.AnnotationContext([
            rr.AnnotationInfo(id=i, label=name, color=tuple(int(c) for c in CELL_COLORS[i]))
            for i, name in enumerate(CELL_NAMES)]), static=True)
        r.log("world/seen", rr.AnnotationContext([
            rr.AnnotationInfo(id=0, label="unseen", color=(0, 0, 0, 0)),
            rr.AnnotationInfo(id=1, label="seen", color=(255, 255, 255, 60))]), static=True)
        mode_labels = [n if n != "lost" else "lost link" for n in MODE_NAMES]
        r.log("world/drones", rr.AnnotationContext([
            rr.AnnotationInfo(id=i, label=name, color=tuple(int(c) for c in MODE_COLORS[i]))
            for i, name in enumerate(mode_labels)]), static=True)
        for path, (name, color) in METRICS.items():
            r.log(f"metrics/{path}", rr.SeriesLines(names=name, colors=[color]), static=True)

    def _time(self, tick: int | None, recv_ns: int) -> None:
        if tick is not None:
            self.rec.set_time(TIMELINE, sequence=int(tick))
        self.rec.set_time("time", timestamp=np.datetime64(int(recv_ns), "ns"))

    # ------------------------------------------------------------------ input
    def handle(self, key: str, payload: bytes, recv_ns: int) -> None:
        self._last_recv = recv_ns
        dec = self.wire.feed(key, bytes(payload))
        if dec.tick is not None and (self.tick is None or dec.tick > self.tick):
            self.tick = dec.tick
        for u in dec.updates:
            if isinstance(u, DroneUpdate):
                if self._drone_tick is not None and u.tick > self._drone_tick:
                    self._log_drones(recv_ns)
                self._drone_tick = u.tick if self._drone_tick is None else max(self._drone_tick, u.tick)
                self._drones[u.id] = u
                self._drones_logged = False
                tr = self._trails.setdefault(u.id, deque(maxlen=self.trail))
                if not tr or tr[-1] != (u.x, u.y):
                    tr.append((u.x, u.y))
                self.grid = u.grid
            elif isinstance(u, TickUpdate):
                self._on_tick(u, recv_ns)
            elif isinstance(u, SnapshotUpdate):
                self._on_snapshot(u.snapshot, recv_ns)
            elif isinstance(u, StatusUpdate):
                self._on_status(u.status, recv_ns)
            elif isinstance(u, EventUpdate):
                if u.kind == "drop":
                    self._drops += 1
                    if not self._status_seen:
                        self._time(u.tick if u.tick is not None else self.tick, recv_ns)
                        self.rec.log("metrics/payload_used", rr.Scalars(self._drops))
                self._time(u.tick if u.tick is not None else self.tick, recv_ns)
                self.rec.log("events", rr.TextLog(f"[{u.source}] {u.text}", level=_LEVELS.get(u.severity, "INFO")))
            elif isinstance(u, Rejected):
                self._time(self.tick, recv_ns)
                self.rec.log("events", rr.TextLog(f"rejected frame on {u.key}: {u.reason} ({u.size} B)",
                                                  level="WARN"))
                self.rec.log("metrics/dropped/rejected", rr.Scalars(sum(self.wire.rejected.values())))

    def _row(self, y: np.ndarray) -> np.ndarray:
        """grid y -> image row (north up)."""
        return (self.grid or 1) - 1 - y

    def _log_drones(self, recv_ns: int) -> None:
        if not self._drones:
            return
        ds = sorted(self._drones.values(), key=lambda d: d.id)
        self._time(self._drone_tick, recv_ns)
        xs = np.array([d.x for d in ds], dtype=np.float32)
        ys = np.array([d.y for d in ds], dtype=np.float32)
        pos = np.stack([xs + 0.5, self._row(ys) + 0.5], axis=1)
        modes = np.array([min(max(d.mode, 0), len(MODE_NAMES) - 1) for d in ds])
        self.rec.log("world/drones", rr.Points2D(pos, class_ids=modes, labels=[str(d.id) for d in ds],
                                                 radii=drone_radius(self.grid), show_labels=True))
        strips, colors = [], []
        for d in ds:
            tr = self._trails.get(d.id)
            if tr and len(tr) > 1:
                a = np.array(tr, dtype=np.float32)
                strips.append(np.stack([a[:, 0] + 0.5, self._row(a[:, 1]) + 0.5], axis=1))
                colors.append(tuple(int(c) for c in MODE_COLORS[min(max(d.mode, 0), len(MODE_COLORS) - 1)]))
        self.rec.log("world/trails", rr.LineStrips2D(strips, colors=colors or None, radii=0.15))
        self._drones_logged = True
        if self._counted_tick != self._drone_tick:
            self.logged_ticks += 1
            self._counted_tick = self._drone_tick

    def _on_end(self, recv_ns: int) -> None:
        """The mission's last tick: no later tick will flush its drones, so log them now, while the viewer
        still runs (at close, a live web viewer's server may stop before it has passed them on)."""
        self.end_seen = True
        if not self._drones_logged:
            self._log_drones(recv_ns)

    def _on_tick(self, u: TickUpdate, recv_ns: int) -> None:
        if u.end:
            self._on_end(recv_ns)
        self._tick_times.append((u.tick, recv_ns))
        if len(self._tick_times) >= 2:
            (t0, n0), (t1, n1) = self._tick_times[0], self._tick_times[-1]
            if t1 > t0 and n1 > n0:
                self._time(u.tick, recv_ns)
                self.rec.log("metrics/tick_rate", rr.Scalars((t1 - t0) * 1e9 / (n1 - n0)))
        self._time(u.tick, recv_ns)
        self.rec.log("metrics/dropped/viewer", rr.Scalars(self.dropped))

    def _on_snapshot(self, s, recv_ns: int) -> None:
        self.grid = s.grid
        self._time(s.tick, recv_ns)
        r = self.rec
        r.log("world/fire", rr.SegmentationImage(np.ascontiguousarray(s.state[::-1])))
        r.log("world/rho_fire", rr.DepthImage(np.ascontiguousarray(s.rho_fire[::-1]), meter=1000.0,
                                              colormap="inferno", depth_range=heat_range(s.rho_fire)))
        r.log("world/rho_cov", rr.DepthImage(np.ascontiguousarray(s.rho_cov[::-1]), meter=1000.0,
                                             colormap="viridis", depth_range=heat_range(s.rho_cov)))
        r.log("world/seen", rr.SegmentationImage(np.ascontiguousarray(s.seen[::-1]).astype(np.uint8)))
        if not self._status_seen:
            r.log("metrics/burned", rr.Scalars(int((s.state == 3).sum())))
            r.log("metrics/seen_pct", rr.Scalars(100.0 * float(s.seen.mean())))

    def _on_status(self, st: dict, recv_ns: int) -> None:
        self._status_seen = True
        tick = st.get("tick") if isinstance(st.get("tick"), int) else self.tick
        self._time(tick, recv_ns)
        r = self.rec

        def num(name):
            v = st.get(name)
            return v if isinstance(v, (int, float)) and not isinstance(v, bool) else None

        if num("burned") is not None:
            r.log("metrics/burned", rr.Scalars(num("burned")))
        if num("payload") is not None:
            r.log("metrics/payload_used", rr.Scalars(num("payload")))
        if num("seen") is not None:
            r.log("metrics/seen_pct", rr.Scalars(100.0 * num("seen")))
        if num("missed") is not None:
            r.log("metrics/dropped/world_missed", rr.Scalars(num("missed")))
        if st.get("end") is True:
            self._on_end(recv_ns)

    def close(self) -> None:
        """Log what is still buffered (the drones of the last tick)."""
        if self._drone_tick is not None and not self._drones_logged:
            self._log_drones(self._last_recv)
        self._drones.clear()

    def stats(self) -> dict:
        return {"samples": sum(self.wire.counts.values()), "ticks": self.logged_ticks, "last_tick": self.tick,
                "rejected": dict(self.wire.rejected), "dropped": self.dropped}
