"""The statistics every experiment, recipe report, evaluation and bench uses: paired bootstrap intervals, the
recipe intervals of a crossed design, the power of a seed set (issue 43), and the paired t interval of a few
seeds or of a bench's pairs (a rate's paired drop).

A recipe is K networks (training seeds), each flown on the same E episode seeds: the (K, E) table of
burned cells is a *crossed* design, since seed j is the same fire for every network.  Its interval resamples
networks and seeds jointly: each bootstrap replicate draws K networks with replacement and one set of E
seeds with replacement, shared by every drawn network (and by the other arm of a comparison, which flew the
same seeds).  Resampling seeds independently for each drawn network instead treats the networks' seed
effects as independent, divides the seed variance by K and gives intervals that are too narrow
(``tests/emberswarm/test_stats_coverage.py`` measures both on synthetic data).

A replicate's mean is computed from resampling counts (``w_net @ table @ w_seed``), never from an indexed
(R, K, E) copy: 10,000 replicates of a 5 x 200 table take a few milliseconds.
"""

from __future__ import annotations

import math

import numpy as np

RESAMPLES = 10_000
LEVEL = 0.95


def _quantiles(means: np.ndarray, level: float) -> list[float]:
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return [float(lo), float(hi)]


def bootstrap_ci(diff: np.ndarray, resamples: int = RESAMPLES, seed: int = 0, level: float = LEVEL) -> list[float]:
    """Percentile bootstrap interval of the mean of ``diff`` (one value per seed; a fixed resampling seed)."""
    diff = np.asarray(diff, dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = diff[rng.integers(0, diff.size, (resamples, diff.size))].mean(axis=1)
    return _quantiles(means, level)


def _counts(rng: np.random.Generator, n: int, resamples: int) -> np.ndarray:
    """(resamples, n) counts of n draws with replacement from n items."""
    return rng.multinomial(n, np.full(n, 1.0 / n), size=resamples).astype(np.float64)


def crossed_means(tables: list[np.ndarray], resamples: int = RESAMPLES, seed: int = 0) -> list[np.ndarray]:
    """Bootstrap replicates of the grand mean of each (K_i networks x E seeds) table, all flown on the same E
    seeds: per replicate each table's networks are drawn with replacement (each table its own) and one set of
    E seeds, shared by every table, is drawn with replacement."""
    tables = [np.asarray(t, dtype=np.float64) for t in tables]
    if any(t.ndim != 2 for t in tables) or len({t.shape[1] for t in tables}) != 1:
        raise ValueError(f"tables must be (networks, seeds) on the same seeds, got {[t.shape for t in tables]}")
    rng = np.random.default_rng(seed)
    e = tables[0].shape[1]
    w_seed = _counts(rng, e, resamples)
    out = []
    for t in tables:
        k = t.shape[0]
        w_net = _counts(rng, k, resamples)
        out.append(np.einsum("re,re->r", w_net @ t, w_seed) / (k * e))
    return out


def hierarchical_ci(diff: np.ndarray, resamples: int = RESAMPLES, seed: int = 0, level: float = LEVEL) -> list[float]:
    """Interval of the mean of ``diff`` (K networks x E seeds, each network's difference against a reference
    flown on the same seeds), networks and seeds resampled jointly (crossed).  One network: the plain
    episode bootstrap of :func:`bootstrap_ci`, so one network's numbers are what they always were."""
    diff = np.asarray(diff, dtype=np.float64)
    if diff.ndim != 2:
        raise ValueError(f"diff must be (networks, seeds), got shape {diff.shape}")
    if diff.shape[0] == 1:
        return bootstrap_ci(diff[0], resamples, seed, level)
    return _quantiles(crossed_means([diff], resamples, seed)[0], level)


def difference_ci(on: np.ndarray, off: np.ndarray, resamples: int = RESAMPLES, seed: int = 0,
                  level: float = LEVEL) -> list[float]:
    """Interval of mean(on) - mean(off), two recipes (K1 x E and K2 x E) flown on the same seeds: each
    recipe's networks resampled, the seeds jointly (crossed).  One network on each side: the paired bootstrap."""
    on, off = np.asarray(on, dtype=np.float64), np.asarray(off, dtype=np.float64)
    if on.ndim != 2 or off.ndim != 2 or on.shape[1] != off.shape[1]:
        raise ValueError(f"on {on.shape} and off {off.shape} must be (networks, seeds) on the same seeds")
    if on.shape[0] == off.shape[0] == 1:
        return bootstrap_ci(on[0] - off[0], resamples, seed, level)
    a, b = crossed_means([on, off], resamples, seed)
    return _quantiles(a - b, level)


def independent_seeds_ci(diff: np.ndarray, resamples: int = RESAMPLES, seed: int = 0,
                         level: float = LEVEL) -> list[float]:
    """The interval this project used before issue 43: networks resampled, then seeds drawn anew for each
    drawn network, as if the networks had flown different fires.  Kept only so that the coverage test can show
    what it got wrong; never reported."""
    diff = np.asarray(diff, dtype=np.float64)
    k, e = diff.shape
    rng = np.random.default_rng(seed)
    nets = rng.integers(0, k, (resamples, k))
    eps = rng.integers(0, e, (resamples, k, e))
    return _quantiles(diff[nets[:, :, None], eps].mean(axis=(1, 2)), level)


def power(paired_sd: float, sizes: list[int], alpha: float = 0.05, target_power: float = 0.8) -> list[dict]:
    """For a paired difference with per-seed SD ``paired_sd``: at each set size its standard error and the
    smallest true effect that a two-sided test at ``alpha`` detects with probability ``target_power``
    (normal approximation: (z_{1-alpha/2} + z_power) x SE)."""
    from scipy.stats import norm

    z = float(norm.ppf(1 - alpha / 2) + norm.ppf(target_power))
    return [{"seeds": n, "se": paired_sd / math.sqrt(n), "min_detectable_effect": z * paired_sd / math.sqrt(n)}
            for n in sizes]


def paired_difference(a: list[float], b: list[float]) -> dict:
    """Mean of the per-seed differences a - b with its 95 % t interval (few seeds: no bootstrap)."""
    from scipy import stats

    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    half = float(stats.t.ppf(0.975, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("nan")
    return {"mean": float(d.mean()), "ci95": [float(d.mean()) - half, float(d.mean()) + half], "n": int(d.size)}


def paired_drop_pct(without: list[float], with_: list[float]) -> dict:
    """The paired drop of a rate, 100 (1 - with / without) per pair, as the benches report it: the drops,
    their median and mean with a 95 % t interval (None below 2 pairs)."""
    from statistics import median

    drops = [100.0 * (1.0 - b / a) for a, b in zip(without, with_, strict=True) if a > 0]
    mean = paired_difference(drops, [0.0] * len(drops)) if len(drops) > 1 else None
    return {"drop_pct": [round(v, 1) for v in drops],
            "drop_pct_median": round(median(drops), 1) if drops else None,
            "drop_pct_mean": None if mean is None else round(mean["mean"], 1),
            "drop_pct_ci95": None if mean is None else [round(v, 1) for v in mean["ci95"]]}
