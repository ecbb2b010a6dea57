"""The world's state: static maps of the scenario and the arrays that change every tick."""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from core.actions import MODE_SEARCH
from core.base import disc_cells
from core.config import Config, ConfigError
from core.counter_rng import STREAM_WORLD_INIT, generator

from . import fire, terrain


@dataclass(frozen=True)
class StaticMaps:
    """What does not change during an episode (shared, never copied, by every state)."""

    cfg: Config
    elevation: np.ndarray  # (N, N) float32 metres
    vegetation: np.ndarray  # (N, N) int8 type index, -1 = non-burnable
    spread_prob: np.ndarray  # (8 * N * N,) float32, fire.spread_table flattened
    burn_ticks: np.ndarray  # (N * N,) int16


@dataclass
class WorldState:
    """Everything that evolves.  Grids are [y, x]; (0, 0) is the south-west corner."""

    static: StaticMaps
    tick: int
    cells: np.ndarray  # (N, N) uint8: 0 empty, 1 vegetation, 2 burning, 3 burned/extinguished
    fuel_left: np.ndarray  # (N, N) int16 ticks of burning left
    rho_fire: np.ndarray  # (N, N) float32
    rho_cov: np.ndarray  # (N, N) float32
    seen: np.ndarray  # (N, N) bool
    x: np.ndarray  # (D,) int64 drone cells
    y: np.ndarray
    payload: np.ndarray  # (D,) int64 balls left
    battery: np.ndarray  # (D,) float64 fraction of capacity
    cooldown: np.ndarray  # (D,) int64
    mode: np.ndarray  # (D,) int64 core.actions.MODE_*
    alive: np.ndarray  # (D,) bool: False for drones lost (distributed runs); they hold no cell
    reward: np.ndarray  # (D,) float32 reward of the last tick
    ignited_total: int  # cells ever ignited in this episode (initial ignitions included)
    # (2, 4) int64: boxes holding the non-zero cells of rho_fire and rho_cov (core.pheromone.Box), kept by the
    # step from tick to tick so that Eq. 4 need not scan 2 N^2 cells for them (about 1 ms a tick at 1000 x
    # 1000); None = unknown (the step scans).  Only the step writes the fields; code that writes them
    # elsewhere sets this to None.
    field_boxes: np.ndarray | None = None

    ARRAYS = ("cells", "fuel_left", "rho_fire", "rho_cov", "seen", "x", "y", "payload", "battery",
              "cooldown", "mode", "alive", "reward")

    @property
    def n_drones(self) -> int:
        return int(self.x.shape[0])

    @property
    def grid(self) -> int:
        return int(self.cells.shape[0])

    def copy(self) -> WorldState:
        boxes = None if self.field_boxes is None else self.field_boxes.copy()
        return dataclasses.replace(self, **{k: getattr(self, k).copy() for k in self.ARRAYS}, field_boxes=boxes)


def base_cells(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """Cells inside the circular base, nearest the centre first (ties by y, then x): core.base.disc_cells."""
    d = cfg.drones
    return disc_cells(d.base_x, d.base_y, d.base_radius, cfg.world.grid)


# A sweep flies each episode seed once per arm (the paper protocol: 10 arms), and an episode's static maps
# depend only on its seed and the sections below, so a process keeps the last ones it drew, up to this many
# bytes (300 x 300: 3.5 MB and ~55 ms a seed; 1000 x 1000: 39 MB).
STATIC_CACHE_BYTES = 256 * 2**20
_STATIC_CACHE: OrderedDict[tuple, tuple[np.ndarray, ...]] = OrderedDict()


def make_static(cfg: Config, seed: int) -> StaticMaps:
    """The episode's terrain, vegetation, spread and burn tables (read-only arrays, shared by every state
    and by every episode of this process with the same seed, grid, terrain, vegetation and fire)."""
    key = (int(seed), cfg.world.grid, repr(cfg.terrain), repr(cfg.vegetation), repr(cfg.fire))  # what is read
    arrays = _STATIC_CACHE.get(key)
    if arrays is None:
        rng = generator(seed, STREAM_WORLD_INIT)
        elev = terrain.elevation(cfg, rng)
        veg = terrain.vegetation(cfg, rng)
        arrays = (elev, veg, fire.spread_table(cfg, elev, veg).reshape(-1), fire.burn_ticks_map(cfg, veg).reshape(-1))
        for a in arrays:
            a.flags.writeable = False
        _STATIC_CACHE[key] = arrays
        while len(_STATIC_CACHE) > 1 and sum(a.nbytes for v in _STATIC_CACHE.values() for a in v) > STATIC_CACHE_BYTES:
            _STATIC_CACHE.popitem(last=False)
    else:
        _STATIC_CACHE.move_to_end(key)
    return StaticMaps(cfg, *arrays)


def _ignition_cells(cfg: Config, veg: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Flat indices of the cells burning at t = 0 (vegetated ones only: bare ground never burns)."""
    n, w = cfg.world.grid, cfg.world
    if isinstance(w.ignitions, list):
        cells = np.unique(np.array([y * n + x for x, y in w.ignitions], dtype=np.int64))
        return cells[veg.reshape(-1)[cells] >= 0] if cells.size else cells
    yy, xx = np.mgrid[0:n, 0:n]
    far = np.hypot(xx - cfg.drones.base_x, yy - cfg.drones.base_y) >= w.ignition_min_base_distance
    candidates = np.flatnonzero((veg >= 0) & far)
    if w.ignitions and candidates.size == 0:
        raise ConfigError(f"no vegetated cell lies {w.ignition_min_base_distance} cells from the base: lower "
                          "world.ignition_min_base_distance or raise vegetation.density")
    centres = rng.choice(candidates, size=min(w.ignitions, candidates.size), replace=False)
    r = w.cluster_radius
    out = []
    for c in centres:
        cy, cx = divmod(int(c), n)
        ys, xs = np.mgrid[max(cy - r, 0):min(cy + r + 1, n), max(cx - r, 0):min(cx + r + 1, n)]
        out.append((ys * n + xs).reshape(-1))
    cells = np.unique(np.concatenate(out)) if out else np.zeros(0, dtype=np.int64)
    return cells[veg.reshape(-1)[cells] >= 0]


def check_base_fits(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """The base's cells (base_cells); a ConfigError naming the values when the swarm does not fit in them."""
    bx, by = base_cells(cfg)
    d = cfg.drones
    if d.count > bx.size:
        raise ConfigError(f"drones.count = {d.count} does not fit the base: drones.base_radius = "
                          f"{d.base_radius} holds {bx.size} cells on this grid")
    return bx, by


def init_state(cfg: Config, seed: int, static: StaticMaps | None = None) -> WorldState:
    """The world at t = 0 of an episode: vegetation, ignitions, drones at the base, empty fields."""
    static = static or make_static(cfg, seed)
    n, d = cfg.world.grid, cfg.drones
    rng = generator(seed, STREAM_WORLD_INIT + 100)
    cells = np.where(static.vegetation >= 0, fire.VEGETATION, fire.EMPTY).astype(np.uint8)
    fuel_left = np.zeros((n, n), dtype=np.int16)
    ign = _ignition_cells(cfg, static.vegetation, rng)
    cells.reshape(-1)[ign] = fire.BURNING
    fuel_left.reshape(-1)[ign] = static.burn_ticks[ign]
    bx, by = check_base_fits(cfg)
    count = d.count
    return WorldState(
        static=static, tick=0, cells=cells, fuel_left=fuel_left,
        rho_fire=np.zeros((n, n), dtype=np.float32), rho_cov=np.zeros((n, n), dtype=np.float32),
        seen=np.zeros((n, n), dtype=bool), x=bx[:count].copy(), y=by[:count].copy(),
        payload=np.full(count, d.payload, dtype=np.int64), battery=np.ones(count),
        cooldown=np.zeros(count, dtype=np.int64), mode=np.full(count, MODE_SEARCH, dtype=np.int64),
        alive=np.ones(count, dtype=bool), reward=np.zeros(count, dtype=np.float32),
        ignited_total=int(ign.size))
