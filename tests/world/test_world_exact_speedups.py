"""The faster world step gives the same bits as the code it replaced.

Each reference below is the earlier implementation, kept here verbatim in substance, so that a later
speed-up that changes a single float32 rounding or a draw's order fails here, not in a regenerated
paper table."""

from __future__ import annotations

import threading

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from core.actions import MOVE_DX, MOVE_DY, N_MOVES
from core.counter_rng import STREAM_FIRE, hash64, uniform
from core.observation import quantise_rho
from core.pheromone import _diffused
from core.windows import _window_index, gather, inner, window_index
from world import fire
from world.sensing import new_cell_counts


def _padded_neighbour_sum(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The earlier neighbour sum: shifts on a copy padded with a zero column."""
    h, w = a.shape
    pw = w + 1
    padded = np.zeros((h, pw), dtype=a.dtype)
    padded[:, :w] = a
    f = padded.reshape(-1)
    total = np.zeros_like(f)
    total[1:] += f[:-1]
    total[:-1] += f[1:]
    col = total + f
    total[pw:] += col[:-pw]
    total[:-pw] += col[pw:]
    return total.reshape(h, pw), padded


def _diffused_before(sub: np.ndarray, mu: float, evap: float) -> np.ndarray:
    dtype = sub.dtype.type
    out, padded = _padded_neighbour_sum(sub)
    out *= dtype(evap * mu / 8.0)
    padded *= dtype(evap * (1.0 - mu))
    out += padded
    return np.ascontiguousarray(out[:, :-1])


_fields = arrays(np.float32, st.tuples(st.integers(1, 12), st.integers(1, 12)),
                 elements=st.floats(0.0, 10.0, width=32) | st.sampled_from([0.0, 1e-9, 1e-38, 1e-45]))


@settings(max_examples=300, deadline=None)
@given(_fields, st.floats(0.0, 1.0), st.floats(0.01, 0.999))
def test_eq4_diffusion_is_bit_for_bit_the_padded_one(rho, mu, evap):
    new, old = _diffused(rho, mu, evap), _diffused_before(rho, mu, evap)
    assert new.shape == old.shape == rho.shape
    assert np.array_equal(new.view(np.uint32), old.view(np.uint32))


def _mix(z: np.ndarray) -> np.ndarray:
    """The earlier splitmix64 finaliser, on numpy arrays and scalars alike."""
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def _hash64_before(*parts):
    with np.errstate(over="ignore"):
        h = np.zeros((), dtype=np.uint64)
        for p in parts:
            h = _mix(h ^ np.asarray(p).astype(np.uint64))
    return h


_ints = st.integers(-(2**63), 2**64 - 1)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(_ints, st.lists(st.integers(-(2**40), 2**40), min_size=0, max_size=6)), min_size=1,
                max_size=6))
def test_hash64_folds_scalars_in_python_ints_to_the_same_values(raw):
    parts = [np.asarray(p, dtype=np.int64) if isinstance(p, list) else p for p in raw]
    # list parts of different lengths would not broadcast: give them each their own axis length 1
    shaped, axis = [], 0
    for p in parts:
        if isinstance(p, np.ndarray):
            shape = [1] * 3
            shape[axis % 3] = p.size
            p = p.reshape(shape) if p.size else p
            axis += 1
        shaped.append(p)
    try:
        expected = _hash64_before(*shaped)
    except ValueError:  # two empty-or-not parts on one axis: no broadcast, nothing to compare
        return
    got = hash64(*shaped)
    assert np.shape(got) == np.shape(expected)
    assert np.array_equal(np.asarray(got, dtype=np.uint64), np.asarray(expected, dtype=np.uint64))


def _fire_step_before(cells, fuel_left, prob_flat, burn_ticks_flat, key, tick):
    """The earlier fire step: draws for (direction, burning cell) pairs in broadcast order."""
    nn = cells.size
    flat, fuel = cells.reshape(-1), fuel_left.reshape(-1)
    burning = np.flatnonzero(flat == fire.BURNING)
    if burning.size == 0:
        return burning
    target = burning[None, :] + (MOVE_DY[:8] * cells.shape[1] + MOVE_DX[:8])[:, None]
    inside = (target >= 0) & (target < nn)
    target = np.where(inside, target, 0)
    d_idx = np.broadcast_to(np.arange(8)[:, None], target.shape)
    p = prob_flat[d_idx * nn + target]
    candidate = inside & (p > 0) & (flat[target] == fire.VEGETATION)
    d_idx, target, p = d_idx[candidate], target[candidate], p[candidate]
    source = np.broadcast_to(burning[None, :], candidate.shape)[candidate]
    u = uniform(key, STREAM_FIRE, tick, source, d_idx)
    ignited = np.unique(target[u < p])
    fuel[burning] -= 1
    out = burning[fuel[burning] <= 0]
    flat[out] = fire.BURNED
    fuel[out] = 0
    flat[ignited] = fire.BURNING
    fuel[ignited] = burn_ticks_flat[ignited]
    return ignited


def test_fire_step_draws_and_burns_as_before_and_counts_what_burns():
    rng = np.random.default_rng(3)
    n = 37
    cells = np.where(rng.random((n, n)) < 0.85, fire.VEGETATION, fire.EMPTY).astype(np.uint8)
    cells[rng.integers(0, n, 6), rng.integers(0, n, 6)] = fire.BURNING
    cells[0, 5] = cells[n - 1, 7] = cells[9, 0] = cells[11, n - 1] = fire.BURNING  # sources on every edge
    burn_ticks = rng.integers(2, 9, n * n).astype(np.int16)
    fuel = np.where(cells == fire.BURNING, 4, 0).astype(np.int16)
    prob = (rng.random(8 * n * n) * 0.6).astype(np.float32)
    for d in range(8):  # no source beyond the grid, as fire.spread_table makes its table
        fire.zero_sourceless_edges(prob[d * n * n:(d + 1) * n * n].reshape(n, n), int(MOVE_DX[d]), int(MOVE_DY[d]))
    a_cells, a_fuel, b_cells, b_fuel = cells.copy(), fuel.copy(), cells.copy(), fuel.copy()
    spread = 0
    for tick in range(40):
        got, burning_after = fire.fire_step(a_cells, a_fuel, prob, burn_ticks, 11, tick)
        expected = _fire_step_before(b_cells, b_fuel, prob, burn_ticks, 11, tick)
        assert np.array_equal(got, expected)
        assert np.array_equal(a_cells, b_cells) and np.array_equal(a_fuel, b_fuel)
        assert burning_after == np.count_nonzero(a_cells == fire.BURNING)
        spread += got.size
    assert spread > 50  # the fire did spread: the comparison saw draws


def _new_cell_counts_before(seen, x, y, radius):
    flat, valid = _window_index(x, y, radius + 1, seen.shape[0])
    unseen = ~gather(seen, flat, valid, True)
    side = 2 * radius + 1
    out = np.empty((x.shape[0], N_MOVES), dtype=np.int64)
    for k in range(N_MOVES):
        r0, c0 = 1 + MOVE_DY[k], 1 + MOVE_DX[k]
        out[:, k] = unseen[:, r0:r0 + side, c0:c0 + side].sum(axis=(1, 2))
    return out


def test_never_seen_counts_by_one_matrix_product_equal_the_window_sums():
    rng = np.random.default_rng(8)
    for n, m, radius in ((20, 15, 3), (9, 4, 0), (30, 40, 2), (12, 0, 3), (25, 6, 7)):
        seen = rng.random((n, n)) < 0.5
        x, y = rng.integers(0, n, m), rng.integers(0, n, m)
        x[:2], y[:2] = 0, n - 1  # windows off the grid
        got = new_cell_counts(seen, x, y, radius)
        assert got.dtype == np.int64 and np.array_equal(got, _new_cell_counts_before(seen, x, y, radius))


def test_quantised_patches_are_np_clip_of_the_rounded_steps():
    rng = np.random.default_rng(2)
    values = np.concatenate([rng.random(500).astype(np.float32) * 80 - 5,
                             np.array([0.0005, 0.0015, 65.5355, 65.536, 1e9, -1e9, 0.0], np.float32)])
    expected = np.clip(np.rint(values / 0.001), 0, np.iinfo(np.uint16).max).astype(np.uint16)
    assert np.array_equal(quantise_rho(values), expected)
    assert np.array_equal(quantise_rho(values.astype(np.float64)),
                          np.clip(np.rint(values.astype(np.float64) / 0.001), 0, 65535).astype(np.uint16))


def test_kept_windows_equal_fresh_ones_in_any_order_of_radii_and_cannot_be_written():
    rng = np.random.default_rng(4)
    n = 30
    for _ in range(20):
        m = int(rng.integers(0, 12))
        x, y = rng.integers(-1, n + 1, m).clip(0, n - 1), rng.integers(0, n, m)
        for radius in rng.permutation([2, 4, 3, 0, 1, 3, 2]):
            flat, valid = window_index(x, y, int(radius), n)
            ref_flat, ref_valid = _window_index(x, y, int(radius), n)
            assert np.array_equal(flat, ref_flat) and np.array_equal(valid, ref_valid)
            assert not flat.flags.writeable and not valid.flags.writeable
        x2 = x.copy()
        if m:
            x2[0] = (x2[0] + 1) % n  # one drone moved: its window moves with it
            assert np.array_equal(window_index(x2, y, 3, n)[0], _window_index(x2, y, 3, n)[0])
    # another thread keeps its own windows and gets the same values
    got = {}
    t = threading.Thread(target=lambda: got.setdefault("w", window_index(np.array([5]), np.array([6]), 2, n)))
    t.start()
    t.join()
    assert np.array_equal(got["w"][0], _window_index(np.array([5]), np.array([6]), 2, n)[0])
    assert np.array_equal(inner(window_index(np.array([5]), np.array([6]), 4, n)[0], 2), got["w"][0])


def test_a_ticks_patches_written_in_one_call_are_the_patches_written_one_by_one():
    """comms.maps.OwnMaps.overwrite writes every arrived patch of a tick at once; the earlier code wrote them
    drone by drone and grew each box with core.pheromone.grow_box.  Same fields, same boxes."""
    from comms.maps import OwnMaps
    from core.config import Config
    from core.pheromone import grow_box

    cfg = Config().replace(world={"grid": 40}, drones={"count": 12})
    rng = np.random.default_rng(9)
    fast, slow = OwnMaps(cfg, 12), OwnMaps(cfg, 12)
    for _ in range(5):  # ticks; the boxes start empty and grow
        drones = rng.choice(12, size=int(rng.integers(0, 13)), replace=False)
        xs, ys = rng.integers(-2, 42, drones.size), rng.integers(-2, 42, drones.size)  # some patches off the grid
        cells, valid = window_index(np.clip(xs, 0, 39), np.clip(ys, 0, 39), 2, 40)
        valid = valid & (rng.random(valid.shape) < 0.9)
        fire_v = rng.random(cells.shape).astype(np.float32)
        cov_v = rng.random(cells.shape).astype(np.float32)
        fast.overwrite(drones, cells, valid, fire_v, cov_v)
        for k, d in enumerate(drones.tolist()):  # the earlier code
            v = valid[k]
            slow.fire[d].reshape(-1)[cells[k][v]] = fire_v[k][v]
            slow.cov[d].reshape(-1)[cells[k][v]] = cov_v[k][v]
            slow.box_fire[d] = grow_box(tuple(slow.box_fire[d]), cells[k][v], 40)
            slow.box_cov[d] = grow_box(tuple(slow.box_cov[d]), cells[k][v], 40)
        for a, b in ((fast.fire, slow.fire), (fast.cov, slow.cov), (fast.box_fire, slow.box_fire),
                     (fast.box_cov, slow.box_cov)):
            assert np.array_equal(a, b)


_sparse = arrays(np.float32, st.tuples(st.integers(1, 14), st.integers(1, 14)),
                 elements=st.sampled_from([0.0, 0.0, 0.0, 0.0005, 0.0015, 0.7, 65.5355, 70.0, 1e-38]))


@settings(max_examples=200, deadline=None)
@given(_sparse)
def test_a_field_quantised_in_its_box_is_the_whole_field_quantised(rho):
    from core.observation import quantise_field
    from core.pheromone import nonzero_box

    whole = quantise_rho(rho)
    assert np.array_equal(quantise_field(rho, nonzero_box(rho)), whole)
    assert np.array_equal(quantise_field(rho, None), whole)


def test_the_world_nodes_snapshot_is_the_float_fields_snapshot():
    """The world node quantises its snapshot's fields inside their kept boxes: the same bytes as the
    encoder quantising both whole float fields."""
    from agent.heuristic import HeuristicPolicy
    from core.config import Config
    from nodes.world import WorldNode
    from protocol import payloads
    from world.sensing import observe
    from world.state import init_state
    from world.step import step

    cfg = Config().replace(world={"grid": 64, "ticks": 30, "ignitions": 3, "ignition_min_base_distance": 15},
                           drones={"count": 8})
    state, policy = init_state(cfg, 4), HeuristicPolicy(cfg)
    for _ in range(30):
        state, _ = step(state, policy.act(observe(state), 4), 4, inplace=True)
    assert state.field_boxes is not None and state.rho_cov.any()
    alive = np.flatnonzero(state.alive)
    floats = payloads.encode_snapshot(payloads.Snapshot(
        state.tick, state.grid, state.cells, state.rho_fire, state.rho_cov, state.seen,
        (alive + 1).astype(np.int64), np.stack([state.x[alive], state.y[alive]], axis=1)))
    assert WorldNode(cfg, "heuristic")._snapshot(state) == floats


@settings(max_examples=60)
@given(arrays(np.float64, st.integers(1, 400), elements=st.sampled_from([-1.5, -0.25, 0.0, 0.5, 2.0]) | st.floats(
    -3, 3, allow_nan=False)))
def test_the_vegetation_ranks_sort_is_the_stable_sort_with_and_without_ties(values):
    from world.terrain import _stable_argsort

    np.testing.assert_array_equal(_stable_argsort(values), np.argsort(values, kind="stable"))


@settings(max_examples=60)
@given(arrays(np.float64, st.integers(0, 300), elements=st.sampled_from([0.0, -0.0, 1e-300]) | st.floats(
    -50, 50, allow_nan=False)), st.sampled_from([0.0, 0.5, 1.2, 2.0, 3.7]))
def test_the_slope_power_is_numpys_power_with_and_without_zeros(values, exponent):
    out = fire.abs_power(values, exponent)
    reference = np.abs(values) ** exponent
    assert out.dtype == reference.dtype and out.tobytes() == reference.tobytes()


@settings(max_examples=60)
@given(arrays(bool, st.tuples(st.integers(0, 30), st.just(7), st.just(7)),
              elements=st.sampled_from([False, False, False, True])))
def test_the_nearest_drone_distance_is_the_minimum_over_every_row(drones):
    from agent.heuristic import DIST2, nearest_drone_d2

    reference = np.where(drones.reshape(len(drones), 1, -1), DIST2[None], np.inf).min(axis=2) if len(drones) \
        else np.zeros((0, 8))
    out = nearest_drone_d2(drones)
    assert out.dtype == np.float64 and out.tobytes() == reference.tobytes()


def _spread_table_before(cfg, elevation: np.ndarray, veg: np.ndarray) -> np.ndarray:
    """The earlier spread table: the slope factor and the fuel factor per cell, on every ground."""
    from core.config import VEGETATION_TYPES

    f, n = cfg.fire, cfg.world.grid
    r0 = max(fire.base_rate(cfg), 0.0)
    ks = np.zeros(veg.shape, dtype=np.float64)
    for i, name in enumerate(VEGETATION_TYPES):
        ks[veg == i] = cfg.vegetation.fuel_factor[name]
    wx, wy = fire.wind_to_vector(f.wind_from_deg)
    z = elevation.astype(np.float64)
    zpad = np.pad(z, 1, mode="edge")
    prob = np.zeros((8, n, n), dtype=np.float32)
    for d in range(8):
        dx, dy = int(MOVE_DX[d]), int(MOVE_DY[d])
        dist = float(np.hypot(dx, dy))
        kw = np.exp(f.wind_factor * f.wind_speed_ms * (dx * wx + dy * wy) / dist)
        tan_phi = (z - zpad[1 - dy:1 - dy + n, 1 - dx:1 - dx + n]) / (dist * cfg.terrain.cell_size_m)
        kphi = np.exp(np.sign(tan_phi) * f.slope_factor * np.abs(tan_phi) ** f.slope_exponent)
        p = np.minimum(1.0 - np.exp(-cfg.fire.spread_scale * (r0 * ks * kw * kphi) / dist), f.max_spread_prob)
        fire.zero_sourceless_edges(p, dx, dy)
        prob[d] = p
    prob[:, veg < 0] = 0
    return prob


@settings(deadline=None, max_examples=40)
@given(st.sampled_from(["flat", "hills", "incline"]), st.sampled_from(["mixed", "grass", "forest"]),
       st.floats(0, 20), st.floats(0, 359), st.floats(0, 45), st.floats(5, 95), st.floats(0.05, 1.0),
       st.integers(0, 2**16))
def test_the_spread_table_by_vegetation_type_is_the_per_cell_one(terrain_kind, veg_kind, wind, wind_from, temp,
                                                                  humidity, top, seed):
    """On level ground the table is computed once per vegetation type (world.fire._spread_table by_type):
    the per-cell table's bits, for any weather; on slopes the per-cell path runs as before."""
    from core.config import Config
    from core.counter_rng import generator
    from world import terrain

    cfg = Config().replace(world={"grid": 24}, terrain={"kind": terrain_kind}, vegetation={"kind": veg_kind},
                           fire={"wind_speed_ms": wind, "wind_from_deg": wind_from, "temperature_c": temp,
                                 "humidity_pct": humidity, "max_spread_prob": top})
    rng = generator(seed, 3)
    elevation, veg = terrain.elevation(cfg, rng), terrain.vegetation(cfg, rng)
    expected = _spread_table_before(cfg, elevation, veg)
    assert np.array_equal(fire.spread_table(cfg, elevation, veg).view(np.uint32), expected.view(np.uint32))
    if terrain_kind == "flat":
        assert np.array_equal(fire._spread_table(cfg, elevation, veg, by_type=True).view(np.uint32),
                              expected.view(np.uint32))
