"""Determinism and reproducibility: seeds, counter-based streams, per-drone policies."""

from __future__ import annotations

import numpy as np
import pytest

from agent.factory import make_policy
from agent.levy import LevyPolicy
from core.actions import Actions
from core.config import Config
from core.counter_rng import drone_uniforms, episode_seed, uniform
from core.pheromone import EMPTY_BOX, nonzero_box
from emberswarm.simulate import config_for_algo, run
from world.episode import run_episode
from world.sensing import observe
from world.state import init_state
from world.step import step

FINAL_ARRAYS = ("cells", "fuel_left", "rho_fire", "rho_cov", "seen", "x", "y", "payload", "battery", "cooldown",
                "mode")


def _cfg(count=12, ticks=60) -> Config:
    return Config().replace(world={"grid": 64, "ticks": ticks, "ignitions": 3, "ignition_min_base_distance": 15},
                            drones={"count": count})


@pytest.mark.parametrize("algo", ["heuristic", "levy", "none"])
def test_same_seed_same_results(algo):
    cfg = config_for_algo(_cfg(), algo)
    res_a, fin_a = run(cfg, algo, make_policy(algo, cfg), 2, 5)
    res_b, fin_b = run(cfg, algo, make_policy(algo, cfg), 2, 5)
    assert res_a["episodes"] == res_b["episodes"]
    assert res_a["summary"] == res_b["summary"]
    for name in FINAL_ARRAYS:
        np.testing.assert_array_equal(getattr(fin_a, name), getattr(fin_b, name), err_msg=name)
    assert fin_a.tick == cfg.world.ticks


def test_different_seed_different_fires():
    cfg = config_for_algo(_cfg(), "none")
    res_a, fin_a = run(cfg, "none", make_policy("none", cfg), 2, 5)
    res_b, fin_b = run(cfg, "none", make_policy("none", cfg), 2, 6)
    assert [e["seed"] for e in res_a["episodes"]] != [e["seed"] for e in res_b["episodes"]]
    assert not np.array_equal(fin_a.cells, fin_b.cells)
    s0, s1 = episode_seed(5, 0), episode_seed(6, 0)
    assert not np.array_equal(init_state(cfg, s0).cells, init_state(cfg, s1).cells)
    # and two episodes of one run start from different fires
    assert not np.array_equal(init_state(cfg, episode_seed(5, 0)).cells, init_state(cfg, episode_seed(5, 1)).cells)


def test_step_is_pure_unless_inplace():
    cfg = _cfg()
    s0 = init_state(cfg, 3)
    snap = s0.copy()
    rng = np.random.default_rng(0)
    acts = Actions(rng.integers(0, 9, cfg.drones.count), rng.random(cfg.drones.count) < 0.5)
    a, ev_a = step(s0, acts, 3)
    b, ev_b = step(s0, acts, 3)
    for name in FINAL_ARRAYS:
        np.testing.assert_array_equal(getattr(s0, name), getattr(snap, name), err_msg=name)
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert s0.tick == 0 and a.tick == 1 and ev_a.ignited == ev_b.ignited
    c, _ = step(s0, acts, 3, inplace=True)
    assert c is s0 and s0.tick == 1
    np.testing.assert_array_equal(c.cells, a.cells)


def test_the_kept_field_boxes_are_the_scanned_ones_and_change_no_bit():
    """The step keeps each field's box of non-zero cells in the state (no scan of the grid next tick): the
    kept box is the tight one a scan finds, and a world that forgets it every tick evolves to the same bits."""
    cfg = _cfg(count=12, ticks=80)
    kept, scanned = init_state(cfg, 3), init_state(cfg, 3)
    rng = np.random.default_rng(1)
    for _ in range(cfg.world.ticks):
        acts = Actions(rng.integers(0, 9, cfg.drones.count), rng.random(cfg.drones.count) < 0.3)
        scanned.field_boxes = None
        step(kept, acts, 3, inplace=True)
        step(scanned, acts, 3, inplace=True)
        for i, rho in enumerate((kept.rho_fire, kept.rho_cov)):
            assert tuple(kept.field_boxes[i].tolist()) == nonzero_box(rho)
    assert kept.field_boxes[1].tolist() != list(EMPTY_BOX)  # the coverage field is not empty
    for name in FINAL_ARRAYS:
        np.testing.assert_array_equal(getattr(kept, name), getattr(scanned, name), err_msg=name)
    copy = kept.copy()
    copy.field_boxes[1] = EMPTY_BOX  # a copy's boxes are its own
    assert tuple(kept.field_boxes[1].tolist()) == nonzero_box(kept.rho_cov)


def test_episode_seeds_depend_only_on_seed_and_index():
    assert [episode_seed(9, k) for k in range(3)] == [episode_seed(9, k) for k in range(3)]
    assert len({episode_seed(9, k) for k in range(50)}) == 50
    assert episode_seed(9, 0) != episode_seed(10, 0)
    assert all(0 <= episode_seed(s, k) < 2**63 for s in (0, 1, 2**62) for k in (0, 7))
    cfg = _cfg(ticks=20)
    one, _ = run(cfg, "heuristic", make_policy("heuristic", cfg), 1, 4)
    three, _ = run(cfg, "heuristic", make_policy("heuristic", cfg), 3, 4)
    assert one["episodes"][0] == three["episodes"][0]
    assert [e["seed"] for e in three["episodes"]] == [episode_seed(4, k) for k in range(3)]


def test_two_algorithms_with_the_same_seed_get_the_same_initial_fires():
    base = _cfg(ticks=20)
    seeds = {}
    for algo in ("none", "heuristic", "levy"):
        cfg = config_for_algo(base, algo)
        res, _ = run(cfg, algo, make_policy(algo, cfg), 2, 8)
        seeds[algo] = [e["seed"] for e in res["episodes"]]
        assert res["episodes"][0]["burned_per_interval"][0] >= 1
    assert seeds["none"] == seeds["heuristic"] == seeds["levy"]
    for s in seeds["none"]:
        a = init_state(config_for_algo(base, "none"), s)
        b = init_state(config_for_algo(base, "heuristic"), s)
        np.testing.assert_array_equal(a.cells, b.cells)
        np.testing.assert_array_equal(a.static.vegetation, b.static.vegetation)
        np.testing.assert_array_equal(a.static.elevation, b.static.elevation)
        assert a.ignited_total == b.ignited_total > 0
        assert a.n_drones == 0 and b.n_drones == base.drones.count


def test_drone_uniforms_of_one_drone_equal_its_row_in_the_batch():
    for tick in (0, 1, 17, 599):
        for stream in (0, 1, 2):
            batch = drone_uniforms(1234, np.array([1, 2, 3]), tick, 8, stream)
            alone = drone_uniforms(1234, np.array([3]), tick, 8, stream)
            assert batch.shape == (3, 8) and alone.shape == (1, 8)
            np.testing.assert_array_equal(alone[0], batch[2])
            assert np.all((batch >= 0) & (batch < 1))
    a = drone_uniforms(1, np.array([3]), 5, 8, 0)
    assert not np.array_equal(a, drone_uniforms(1, np.array([3]), 6, 8, 0))  # tick matters
    assert not np.array_equal(a, drone_uniforms(1, np.array([3]), 5, 8, 1))  # stream matters
    assert not np.array_equal(a, drone_uniforms(2, np.array([3]), 5, 8, 0))  # seed matters
    assert np.unique(a).size == 8  # slots differ


def test_uniform_is_roughly_uniform():
    u = uniform(7, 2, np.arange(200_000))
    assert u.min() >= 0 and u.max() < 1
    hist = np.histogram(u, bins=10, range=(0, 1))[0]
    assert np.all(np.abs(hist - 20_000) < 800)
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 0.01


def _record_episode(cfg, algo, seed):
    """Run the in-process sim, keeping each tick's observations of all drones and the batch actions."""
    policy = make_policy(algo, cfg)
    state = init_state(cfg, seed)
    policy.reset()
    log = []
    for _ in range(cfg.world.ticks):
        obs = observe(state)
        acts = policy.act(obs, seed)
        log.append((obs, acts))
        state, _ = step(state, acts, seed, inplace=True)
    return log


def _fire_near_base_cfg(ticks):
    return Config().replace(
        world={"grid": 48, "ticks": ticks, "ignitions": [[14, 14], [15, 14], [20, 9], [9, 22]]},
        vegetation={"kind": "forest", "density": 1.0}, fire={"temperature_c": 35.0, "humidity_pct": 20.0},
        drones={"count": 16})


def test_heuristic_acts_the_same_for_a_drone_alone_as_in_the_batch():
    cfg = _fire_near_base_cfg(45)
    seed = episode_seed(3, 0)
    log = _record_episode(cfg, "heuristic", seed)
    policy = make_policy("heuristic", cfg)
    drops = 0
    for t, (obs, batch) in enumerate(log):
        assert obs.tick == t
        for i in range(len(obs)):
            alone = policy.act(obs.rows([i]), seed)
            assert alone.move.tolist() == [batch.move[i]], (t, i)
            assert alone.drop.tolist() == [batch.drop[i]], (t, i)
            drops += int(batch.drop[i])
    assert drops > 0  # the drop decision was exercised too
    # the moves vary across drones (not a degenerate constant policy)
    assert np.unique(log[10][1].move).size > 2


def test_levy_acts_the_same_for_a_drone_alone_replayed_through_its_observations():
    cfg = _fire_near_base_cfg(60)
    seed = episode_seed(3, 1)
    log = _record_episode(cfg, "levy", seed)
    for i in (0, 7, 15):
        solo = LevyPolicy(cfg)
        for t, (obs, batch) in enumerate(log):
            alone = solo.act(obs.rows([i]), seed)
            assert alone.move.tolist() == [batch.move[i]], (t, i)
            assert alone.drop.tolist() == [batch.drop[i]], (t, i)
    moves = np.array([a.move for _, a in log])
    assert np.unique(moves).size >= 6


def test_run_episode_matches_a_manual_loop():
    cfg = _cfg(ticks=30)
    seed = episode_seed(2, 0)
    ep = run_episode(cfg, make_policy("levy", cfg), seed)
    log = _record_episode(cfg, "levy", seed)
    state = init_state(cfg, seed)
    for _, acts in log:
        state, _ = step(state, acts, seed, inplace=True)
    for name in FINAL_ARRAYS:
        np.testing.assert_array_equal(getattr(ep.final, name), getattr(state, name), err_msg=name)
    assert ep.record["ticks"] == 30


def test_static_maps_are_drawn_once_a_seed_and_scenario_and_equal_a_fresh_draw(monkeypatch):
    """make_static keeps the maps it drew (a sweep flies each seed once per arm): the same seed and scenario
    share read-only arrays equal to a fresh draw; another seed, grid or fire section draws its own."""
    from world import state as state_mod

    cfg = _cfg()
    first = state_mod.make_static(cfg, 7)
    again = state_mod.make_static(config_for_algo(cfg.replace(drones={"count": 5}), "hg"), 7)  # other arm
    assert again.elevation is first.elevation and again.spread_prob is first.spread_prob
    assert again.cfg.drones.count == 5  # each state still holds its own config
    with pytest.raises(ValueError, match="read-only"):
        first.spread_prob[0] = 1.0
    monkeypatch.setattr(state_mod, "_STATIC_CACHE", type(state_mod._STATIC_CACHE)())
    fresh = state_mod.make_static(cfg, 7)
    assert fresh.elevation is not first.elevation
    for name in ("elevation", "vegetation", "spread_prob", "burn_ticks"):
        assert np.array_equal(getattr(fresh, name), getattr(first, name)), name
    windy = cfg.replace(fire={"wind_speed_ms": cfg.fire.wind_speed_ms + 3.0})
    for other in (state_mod.make_static(cfg, 8), state_mod.make_static(windy, 7),
                  state_mod.make_static(cfg.replace(world={"grid": 48}), 7)):
        assert other.spread_prob is not fresh.spread_prob
    assert not np.array_equal(state_mod.make_static(windy, 7).spread_prob, fresh.spread_prob)
    monkeypatch.setattr(state_mod, "STATIC_CACHE_BYTES", 0)  # over the budget: only the newest is kept
    state_mod.make_static(cfg, 9)
    assert len(state_mod._STATIC_CACHE) == 1
