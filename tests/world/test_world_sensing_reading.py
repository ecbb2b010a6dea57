"""The sensing reading of issue 11: one footprint for seen cells, N_new / N_old and R_new; reward and
observation options that change only what they name; the paper's reading kept bit for bit."""

import hashlib

import numpy as np
import pytest

from agent.heuristic import HeuristicPolicy
from core.actions import MOVE_DX, MOVE_DY, N_MOVES, Actions
from core.config import ConfigError, load
from core.observation import OBS_DIMS, features
from core.pheromone import diffuse_evaporate
from emberswarm.experiments.sensing import reach_bound, sensing_reading
from world.sensing import new_cell_counts, observe
from world.state import init_state
from world.step import step

# The reading before issue 11 (5x5 footprint, 5x5 N_new patch, 5x5 reward window), and the sha256 of the
# rewards of every tick of one heuristic episode, recorded with the code of commit e5d968f (before the
# change) by the loop in test_paper_reward_is_unchanged_bit_for_bit.
PAPER_READING = {"drones": {"count": 12, "base_x": 4, "base_y": 4, "seen_radius": 2},
                 "heuristic": {"count_radius": 2}, "reward": {"window_radius": 2, "kind": "paper"},
                 "pheromone": {"boundary": "absorbing"}}
PAPER_REWARD_SHA256 = "a35fb8d1c0007829a70d0c6b727a2dfbcad02f8a8f42b0965f1b17fdc44307e4"


def test_paper_reward_is_unchanged_bit_for_bit():
    cfg = load(None, {"world": {"grid": 60, "ticks": 120, "ignition_min_base_distance": 15}, **PAPER_READING})
    policy, state, h = HeuristicPolicy(cfg), init_state(cfg, 7), hashlib.sha256()
    for _ in range(120):
        state, _ = step(state, policy.act(observe(state), 7), 7, inplace=True)
        h.update(state.reward.tobytes())
    assert h.hexdigest() == PAPER_REWARD_SHA256


def _lone_drone(radius: int, grid: int = 80):
    """One drone in the middle of an unseen, fire-free grid, with the footprint of ``radius``."""
    cfg = sensing_reading(load(None, {"world": {"grid": grid, "ticks": 50, "ignitions": 0},
                                      "drones": {"count": 1, "base_x": grid // 2, "base_y": grid // 2,
                                                 "base_radius": 0.5},
                                      "reward": {"r_overlap": 0.0, "r_edge": 0.0}}), radius)
    state = init_state(cfg, 1)
    return cfg, state


@pytest.mark.parametrize("radius", [1, 2, 3, 5, 7])
@pytest.mark.parametrize("move, per_tick", [(0, "side"), (1, "diagonal"), (2, "side"), (5, "diagonal")])
def test_a_straight_flight_sees_side_or_2side_minus_1_new_cells(radius, move, per_tick):
    cfg, state = _lone_drone(radius)
    side = 2 * radius + 1
    want = side if per_tick == "side" else 2 * side - 1
    state, ev = step(state, Actions(np.array([move]), np.array([False])), 1)  # the first footprint
    assert ev.newly_seen == side * side
    for _ in range(10):
        n_new = observe(state).n_new[0, move]
        state, ev = step(state, Actions(np.array([move]), np.array([False])), 1)
        assert ev.newly_seen == want
        assert n_new == want  # N_new of Eq. 2 counts exactly what the move reveals
        assert state.reward[0] == pytest.approx(cfg.reward.r_new * want, rel=1e-6)  # R_new pays the same cells


@pytest.mark.parametrize("radius", [2, 3, 6])
def test_new_cell_counts_equal_a_brute_force_count(radius):
    rng = np.random.default_rng(radius)
    seen = rng.random((30, 30)) < 0.4
    x, y = rng.integers(0, 30, 40), rng.integers(0, 30, 40)
    got = new_cell_counts(seen, x, y, radius)
    for i in range(x.size):
        for k in range(N_MOVES):
            cx, cy = x[i] + MOVE_DX[k], y[i] + MOVE_DY[k]
            n = sum(1 for dy in range(-radius, radius + 1) for dx in range(-radius, radius + 1)
                    if 0 <= cx + dx < 30 and 0 <= cy + dy < 30 and not seen[cy + dy, cx + dx])
            assert got[i, k] == n


def test_reward_kind_changes_only_r_fire():
    """Same seed, same actions: the worlds are identical; the rewards differ by r_fire * (put out - contact)."""
    over = {"world": {"grid": 40, "ticks": 60, "ignitions": [[20, 20], [22, 21]], "cluster_radius": 3},
            "drones": {"count": 8, "base_x": 18, "base_y": 18, "base_radius": 3.0}}
    a, b = load(None, over), load(None, {**over, "reward": {"kind": "extinguished"}})
    sa, sb = init_state(a, 3), init_state(b, 3)
    policy = HeuristicPolicy(a)
    differed = 0
    for _ in range(60):
        acts = policy.act(observe(sa), 3)
        put_out_cells = (sa.cells == 2)
        sa, ea = step(sa, acts, 3)
        sb, _ = step(sb, acts, 3)
        for f in ("cells", "rho_fire", "rho_cov", "seen", "x", "y", "payload", "battery"):
            assert np.array_equal(getattr(sa, f), getattr(sb, f)), f
        contact = (ea.detected | ea.dropped).astype(np.float64)
        diff = sb.reward.astype(np.float64) - sa.reward.astype(np.float64)
        assert np.all(diff[~ea.dropped] == pytest.approx(-a.reward.r_fire * contact[~ea.dropped], abs=1e-5))
        if ea.dropped.any():
            assert put_out_cells.any()
            assert np.all(diff[ea.dropped] > -a.reward.r_fire - 1e-5)  # a drop puts out >= 1 cell
            differed += 1
    assert differed > 0, "the scenario must make drones drop"


def test_extended_observation_adds_what_the_heuristic_uses():
    cfg = load(None, {"world": {"grid": 40}, "drones": {"count": 6}})
    obs = observe(init_state(cfg, 2))
    paper = features(obs, "paper", cfg.drones.payload, cfg.pheromone.cap, cfg.heuristic.count_radius)
    ext = features(obs, "extended", cfg.drones.payload, cfg.pheromone.cap, cfg.heuristic.count_radius)
    assert paper.shape == (6, OBS_DIMS["paper"]) == (6, 54) and ext.shape == (6, OBS_DIMS["extended"])
    assert np.array_equal(ext[:, :54], paper)
    cells = (2 * cfg.heuristic.count_radius + 1) ** 2
    assert np.allclose(ext[:, 54:62], obs.n_new / cells)
    assert np.array_equal(ext[:, 62:111], obs.burning.reshape(6, -1))


@pytest.mark.parametrize("key, value, name", [
    ("reward", {"kind": "detected_maybe"}, "reward.kind"),
    ("observation", {"kind": "huge"}, "observation.kind"),
    ("pheromone", {"boundary": "periodic"}, "pheromone.boundary"),
    ("drones", {"seen_radius": 8}, "drones.seen_radius"),
    ("heuristic", {"count_radius": -1}, "heuristic.count_radius"),
    ("train", {"loss": "l1"}, "train.loss"),
    ("train", {"eval_every": 0}, "train.eval_every"),
])
def test_bad_option_values_name_the_key(key, value, name):
    with pytest.raises(ConfigError, match=name.replace(".", r"\.")):
        load(None, {key: value})


def test_reflecting_border_keeps_the_mass_absorbing_loses_it():
    rho = np.zeros((12, 9), dtype=np.float64)
    rho[0, 0], rho[0, 5], rho[11, 8], rho[6, 4] = 1.0, 2.0, 0.5, 3.0
    kept = diffuse_evaporate(rho, None, 0.4, 1.0, None, reflect=True)
    lost = diffuse_evaporate(rho, None, 0.4, 1.0, None, reflect=False)
    assert kept.sum() == pytest.approx(rho.sum(), rel=1e-12)
    assert lost.sum() < rho.sum() - 0.1
    assert np.array_equal(kept[1:-1, 1:-1], lost[1:-1, 1:-1])  # the interior reads both the same


def test_reach_bound_caps_what_any_policy_sees():
    cfg = load(None)
    assert reach_bound(cfg, 3, 151) < 0.78  # Fig. 7's 78 % at t = 151 is out of reach at one cell per tick
    assert reach_bound(cfg, 3, 10_000) == 1.0
