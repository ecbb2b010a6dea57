"""The recipe intervals cover the truth about 95 % of the time on synthetic crossed data (issue 43).

Synthetic burned-cell differences with the variances our recipes show: a network effect (training seeds), a
seed effect shared by every network (the same fire), and their interaction; the true mean is 0.  The crossed
bootstrap (emberswarm.stats) covers it in about 95 % of draws, for a recipe against a single reference (the
heuristic) and for a recipe against a recipe; the interval used before issue 43, which drew the seeds anew
for each network, covers far less.  Every draw is seeded: the test is deterministic.
"""

import numpy as np

from emberswarm.stats import bootstrap_ci, crossed_means, difference_ci, hierarchical_ci, independent_seeds_ci, power

SD_NET, SD_SEED, SD_CELL = 80.0, 900.0, 300.0  # between-network, per-seed paired, interaction (cells)
DRAWS = 300
RESAMPLES = 1000


def _table(rng: np.random.Generator, k: int, e: int, seed_effect: np.ndarray) -> np.ndarray:
    return rng.normal(0, SD_NET, (k, 1)) + seed_effect[None, :] + rng.normal(0, SD_CELL, (k, e))


def _coverage(ci, draws: int, make) -> float:
    rng = np.random.default_rng(43)
    hits = 0
    for d in range(draws):
        lo, hi = ci(*make(rng), resamples=RESAMPLES, seed=d)
        hits += lo <= 0.0 <= hi
    return hits / draws


def test_crossed_interval_covers_a_recipe_against_the_heuristic():
    def make(rng):
        return (_table(rng, 5, 100, rng.normal(0, SD_SEED, 100)),)

    assert 0.93 <= _coverage(hierarchical_ci, DRAWS, make) <= 0.98


def test_crossed_interval_covers_a_recipe_against_a_recipe():
    def make(rng):
        shared = rng.normal(0, SD_SEED, 100)  # the same fires for both recipes
        return _table(rng, 5, 100, shared + rng.normal(0, SD_SEED / 2, 100)), _table(rng, 3, 100, shared)

    assert 0.93 <= _coverage(difference_ci, DRAWS, make) <= 0.98


def test_drawing_seeds_anew_for_each_network_is_too_narrow():
    def make(rng):
        return (_table(rng, 5, 100, rng.normal(0, SD_SEED, 100)),)

    assert _coverage(independent_seeds_ci, 100, make) < 0.85


def test_one_network_is_the_plain_episode_bootstrap_and_counts_give_the_indexed_mean():
    rng = np.random.default_rng(0)
    row = rng.normal(0, 1, 30)
    assert hierarchical_ci(row[None, :]) == bootstrap_ci(row)
    # a table whose every entry is equal has that mean in every replicate
    assert np.allclose(crossed_means([np.full((4, 7), 3.0)], resamples=50)[0], 3.0)
    # a network that is always +100 and one always -100, no seed variance: the interval spans the two
    lo, hi = hierarchical_ci(np.array([[100.0] * 10, [-100.0] * 10]))
    assert lo == -100.0 and hi == 100.0


def test_power_table():
    p = power(930.0, [20, 100, 200])
    assert [round(r["se"]) for r in p] == [208, 93, 66]
    # (1.96 + 0.84) x SE
    assert abs(p[1]["min_detectable_effect"] / p[1]["se"] - 2.8016) < 1e-3
