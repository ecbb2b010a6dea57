"""Fire spread: the cellular automaton of Wang Xuehua et al. (improved Karafyllidis-Thanailakis rule).

Rate of spread (Wang Zhengfei model, coefficients in FireConfig):
    R0 = a*T + b*W + c*(100 - h) + d          (T deg C, W Beaufort, h relative humidity %)
    R  = max(R0, 0) * Ks * Kw * Kphi
    Kw   = exp(wind_factor * V * cos(theta))      theta: angle between wind and spread direction
    Kphi = exp(+-slope_factor * |tan(phi)|^e)     + uphill, - downhill
Mapping to the automaton: a burning cell ignites each vegetated Moore neighbour independently per tick
with probability  p = 1 - exp(-spread_scale * R / dist),  dist = 1 or sqrt(2) for diagonals, i.e. a
Poisson process whose rate is the spread rate in cells per tick.  Weather and terrain are static in an
episode, so p is tabulated once per direction (8, N, N) and the step only gathers from it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from core.actions import MOVE_DX, MOVE_DY
from core.cells import BURNED, BURNING, EMPTY, VEGETATION  # noqa: F401  (fire.EMPTY: the world speaks of them so)
from core.config import VEGETATION_TYPES, Config
from core.counter_rng import STREAM_FIRE, hash64, uniform
from core.pheromone import compiled_kernels

DIRS = 8  # moves 0..7 of core.actions are also the 8 spread directions


def beaufort(speed_ms: float) -> float:
    """Wind force on the Beaufort scale (continuous), from V = 0.836 * B^1.5 m/s."""
    return float((max(speed_ms, 0.0) / 0.836) ** (2.0 / 3.0))


def base_rate(cfg: Config) -> float:
    """R0 of the scenario's weather (may be <= 0: then fire does not spread)."""
    f = cfg.fire
    return (f.coef_temperature * f.temperature_c + f.coef_wind * beaufort(f.wind_speed_ms)
            + f.coef_humidity * (100.0 - f.humidity_pct) + f.r0_offset)


def wind_to_vector(wind_from_deg: float) -> tuple[float, float]:
    """Unit (x, y) vector the wind blows toward (meteorological 'from' + 180 degrees; 0 = north)."""
    b = np.deg2rad((wind_from_deg + 180.0) % 360.0)
    return float(np.sin(b)), float(np.cos(b))


def spread_table(cfg: Config, elevation: np.ndarray, veg: np.ndarray) -> np.ndarray:
    """prob[d, y, x]: probability per tick that cell (y, x) is ignited by its burning neighbour at
    (x - dx_d, y - dy_d), i.e. by fire travelling in direction d.  float32 (8, N, N)."""
    level = elevation.size == 0 or bool(np.all(elevation == elevation.flat[0]))
    return _spread_table(cfg, elevation, veg, by_type=level)


def _spread_table(cfg: Config, elevation: np.ndarray, veg: np.ndarray, by_type: bool) -> np.ndarray:
    """:func:`spread_table`; ``by_type`` (level ground only): every slope is zero, so Kphi = exp(0) = 1 and a
    cell's rate depends on its vegetation type alone, and the same operations run on one value per type, then
    looked up per cell (a world's set-up a few ms faster; the same bits: tests/world/test_world_exact_speedups.py)."""
    f, n = cfg.fire, cfg.world.grid
    r0 = max(base_rate(cfg), 0.0)
    factors = np.array([0.0] + [cfg.vegetation.fuel_factor[name] for name in VEGETATION_TYPES])  # bare ground 0
    ks = factors if by_type else factors[veg.astype(np.int64) + 1]
    wx, wy = wind_to_vector(f.wind_from_deg)
    z = elevation.astype(np.float64)
    zpad = np.pad(z, 1, mode="edge")
    prob = np.zeros((DIRS, n, n), dtype=np.float32)
    for d in range(DIRS):
        dx, dy = int(MOVE_DX[d]), int(MOVE_DY[d])
        dist = float(np.hypot(dx, dy))
        kw = np.exp(f.wind_factor * f.wind_speed_ms * (dx * wx + dy * wy) / dist)
        rate = r0 * ks * kw
        if not by_type:
            source_z = zpad[1 - dy:1 - dy + n, 1 - dx:1 - dx + n]
            tan_phi = (z - source_z) / (dist * cfg.terrain.cell_size_m)
            rate = rate * np.exp(np.sign(tan_phi) * f.slope_factor * abs_power(tan_phi, f.slope_exponent))
        p = 1.0 - np.exp(-cfg.fire.spread_scale * rate / dist)
        p = np.minimum(p, f.max_spread_prob)
        if by_type:
            p = p[veg.astype(np.int64) + 1]
        zero_sourceless_edges(p, dx, dy)
        prob[d] = p
    prob[:, veg < 0] = 0
    return prob


def abs_power(x: np.ndarray, exponent: float) -> np.ndarray:
    """``np.abs(x) ** exponent``, the same bits: for exponent > 0 a zero stays zero without going through pow,
    whose zero base is its slow path (4x slower than any other here; flat ground is all zeros).  pow is
    elementwise, so the non-zero cells give what they give in the whole array."""
    a = np.abs(x)
    if exponent <= 0:
        return a**exponent
    out = np.zeros_like(a)
    nonzero = a != 0
    out[nonzero] = a[nonzero] ** exponent
    return out


def zero_sourceless_edges(p: np.ndarray, dx: int, dy: int) -> None:
    """No source outside the grid: zero (in place) the edge rows/columns of a direction's [y, x] plane of
    spread probabilities whose source cell, at (x - dx, y - dy), would lie off the grid.  fire_step relies
    on it: its targets that wrap across the east or west edge read exactly these zeros."""
    if dx > 0:
        p[:, :dx] = 0
    if dx < 0:
        p[:, dx:] = 0
    if dy > 0:
        p[:dy, :] = 0
    if dy < 0:
        p[dy:, :] = 0


def burn_ticks_map(cfg: Config, veg: np.ndarray) -> np.ndarray:
    """Ticks each cell burns once ignited (int16; 0 where nothing can burn)."""
    out = np.zeros(veg.shape, dtype=np.int16)
    for i, name in enumerate(VEGETATION_TYPES):
        out[veg == i] = cfg.vegetation.burn_ticks[name]
    return out


def fire_step(cells: np.ndarray, fuel_left: np.ndarray, prob_flat: np.ndarray, burn_ticks_flat: np.ndarray,
              key: int, tick: int) -> tuple[np.ndarray, int]:
    """Advance the fire of one world one tick (:func:`fire_steps` of a stack of one)."""
    ignited, burning = fire_steps(cells[None], fuel_left[None], prob_flat[None], burn_ticks_flat[None],
                                  np.array([key]), np.array([tick]))
    return ignited, int(burning[0])


def fire_steps(cells: np.ndarray, fuel_left: np.ndarray, prob: np.ndarray, burn_ticks: np.ndarray,
               keys: np.ndarray, ticks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Advance the fire of B worlds one tick, in place on ``cells`` and ``fuel_left`` (both (B, N, N)
    [y, x]; ``prob`` (B, 8 N N) and ``burn_ticks`` (B, N N) their tables; ``keys``, ``ticks`` (B,)).

    Spread is evaluated only from burning cells (sparse): one draw per (burning cell, direction)
    whose target is unburnt vegetation, keyed by (its world's key and tick, source cell, direction), so
    a world's fire does not depend on the others of its stack.  Cells burning at the start of the tick
    then lose one tick of fuel and burn out at zero.  Returns the newly ignited cells (flat indices
    into the stack, world by world, ascending) and each world's number of cells burning after the tick.
    """
    nb, nn = cells.shape[0], cells[0].size
    flat = cells.reshape(-1)
    fuel = fuel_left.reshape(-1)
    kernel = _spread_kernel()
    if kernel is None:
        burning = np.flatnonzero(flat == BURNING)
    else:
        whole = flat.size - flat.size % 8
        burning = kernel.burning_cells(flat[:whole].view(np.uint64), flat[whole:])
    if burning.size == 0:
        return burning, np.zeros(nb, dtype=np.int64)
    world = burning // nn if nb > 1 else None
    if kernel is not None:
        prefix = np.array([hash64(int(k), STREAM_FIRE, int(t)) for k, t in zip(keys, ticks, strict=True)],
                          dtype=np.uint64)
        ignited = np.unique(kernel.spread_hits(flat, prob.reshape(-1), burning, prefix, _offsets(cells.shape[-1]), nn))
    else:
        ignited = _reached(flat, prob, burning, world, keys, ticks, cells.shape[-1], nn)
    fuel[burning] -= 1
    out = burning[fuel[burning] <= 0]
    flat[out] = BURNED
    fuel[out] = 0
    flat[ignited] = BURNING
    fuel[ignited] = burn_ticks.reshape(-1)[ignited]
    # ignited cells were vegetation, not burning
    if world is None:
        return ignited, np.array([burning.size - out.size + ignited.size], dtype=np.int64)
    return ignited, (np.bincount(world, minlength=nb) - np.bincount(out // nn, minlength=nb)
                     + np.bincount(ignited // nn, minlength=nb))


def _reached(flat: np.ndarray, prob: np.ndarray, burning: np.ndarray, world: np.ndarray | None, keys: np.ndarray,
             ticks: np.ndarray, width: int, nn: int) -> np.ndarray:
    """The numpy reference of the spread draws (world.fire_kernel.spread_hits): the cells of the stack
    (``flat``) that the ``burning`` ones ignite this tick, ascending.  ``world``: each burning cell's world
    (None for a stack of one)."""
    start = 0 if world is None else world * nn  # where each burning cell's world starts
    local = burning - start
    # Targets by flat offset inside the world.  A move across the east or west edge wraps into the next
    # row, but exactly those wrapped targets have probability 0 in the table (no source beyond the edge),
    # so they never ignite; targets beyond the north or south edge fall outside the world and are masked.
    target = local[None, :] + _offsets(width)[:, None]
    inside = (target >= 0) & (target < nn)
    target = np.where(inside, target, 0)
    table = _dir_starts(nn) + target
    if world is not None:
        table += world * (DIRS * nn)
        target += start
    p = prob.reshape(-1)[table]
    candidate = inside & (p > 0) & (flat[target] == VEGETATION)
    d_idx, which = np.nonzero(candidate)  # row-major: the order of boolean indexing
    target, p, source = target[candidate], p[candidate], local[which]
    if world is None:
        u = uniform(int(keys[0]), STREAM_FIRE, int(ticks[0]), source, d_idx)
    else:  # the same hash with each draw's own key and tick (array parts fold exactly as scalar ones)
        w = world[which]
        u = uniform(np.asarray(keys, dtype=np.int64)[w], STREAM_FIRE, np.asarray(ticks, dtype=np.int64)[w], source,
                    d_idx)
    return np.unique(target[u < p])


def warm_spread_kernel() -> None:
    """Load (or compile) the spread kernel now, as core.pheromone.warm_kernel does Eq. 4's: its first call
    takes about a second without numba's cache, which a tick should not spend."""
    if _spread_kernel() is not None:
        cells = np.full((1, 1, 2), VEGETATION, dtype=np.uint8)
        cells[0, 0, 0] = BURNING
        fire_steps(cells, np.ones((1, 1, 2), dtype=np.int16), np.zeros((1, DIRS * 2), dtype=np.float32),
                   np.ones((1, 2), dtype=np.int16), np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64))


def _spread_kernel():
    """world.fire_kernel, or None where the numpy reference runs (numba is not installed, or
    ``EMBERSWARM_KERNEL=numpy``: the switch of core.pheromone.compiled_kernels)."""
    if compiled_kernels() is None:
        return None
    from . import fire_kernel

    return fire_kernel


@lru_cache(maxsize=8)
def _dir_starts(nn: int) -> np.ndarray:
    """(8, 1): where each direction's plane starts in the flattened (8, N, N) spread table."""
    return (np.arange(DIRS, dtype=np.int64) * nn)[:, None]


@lru_cache(maxsize=8)
def _offsets(n: int) -> np.ndarray:
    """Flat index offset of the neighbour in each of the 8 directions on an n-wide grid."""
    return MOVE_DY[:DIRS] * n + MOVE_DX[:DIRS]
