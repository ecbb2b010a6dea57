"""A recipe (a config plus a collect mode) is trained with several training seeds: it is reported as the
mean over its networks, with an interval that includes their spread (issue 24, docs/RESULTS.md).

``--policies DIR`` names a recipe: every ``*.safetensors`` in DIR, or every ``DIR/*/policy.safetensors``
(a folder of `emberswarm train --out` runs).  A file names a recipe of one network.

The interval is a two-level bootstrap of the paired difference against a reference arm flown on the same
seeds: resample the networks (training seeds) with replacement, then the episode seeds with replacement,
and take the mean of the resampled (network, seed) differences.  With one network it is the plain
episode bootstrap of experiment.bootstrap_ci, so one network's numbers are what they always were.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

RESAMPLES = 10_000


def recipe_networks(path: str | Path) -> list[Path]:
    """The networks of the recipe at ``path`` (sorted by path), or ``[path]`` for a single file."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise FileNotFoundError(f"--policies {str(path)!r} is neither a policy file nor a folder")
    nets = sorted(path.glob("*.safetensors")) or sorted(path.glob("*/policy.safetensors"))
    if not nets:
        raise FileNotFoundError(f"--policies {str(path)!r} holds no *.safetensors and no */policy.safetensors")
    return nets


def hierarchical_ci(diff: np.ndarray, resamples: int = RESAMPLES, seed: int = 0, level: float = 0.95) -> list[float]:
    """95 % interval of the mean of ``diff`` (K networks x E seeds), resampling networks, then seeds."""
    from .experiments.paper import bootstrap_ci

    diff = np.asarray(diff, dtype=np.float64)
    if diff.ndim != 2:
        raise ValueError(f"diff must be (networks, seeds), got shape {diff.shape}")
    k, e = diff.shape
    if k == 1:
        return bootstrap_ci(diff[0], resamples, seed, level)
    rng = np.random.default_rng(seed)
    nets = rng.integers(0, k, (resamples, k))
    eps = rng.integers(0, e, (resamples, k, e))
    means = diff[nets[:, :, None], eps].mean(axis=(1, 2))
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return [float(lo), float(hi)]


def recipe_paired(burned: np.ndarray, reference: np.ndarray) -> dict:
    """The recipe's burned cells (K networks x E seeds) against the reference's (E,) on the same seeds."""
    burned = np.asarray(burned, dtype=np.float64)
    diff = burned - np.asarray(reference, dtype=np.float64)[None, :]
    per_net = diff.mean(axis=1)
    return {"mean": float(diff.mean()), "ci95": hierarchical_ci(diff), "networks": int(diff.shape[0]),
            "n": int(diff.shape[1]), "per_network_mean": [float(v) for v in per_net],
            "spread": [float(per_net.min()), float(per_net.max())],
            "lower_than_reference": int((diff.mean(axis=0) < 0).sum())}


def recipe_difference(on: np.ndarray, off: np.ndarray, resamples: int = RESAMPLES, seed: int = 0,
                      level: float = 0.95) -> dict:
    """Recipe ``on`` (K1 networks x E seeds) against recipe ``off`` (K2 x E) on the same seeds: the difference of
    the recipes' means, its interval resampling each recipe's networks and, jointly, the seeds.  With one
    network on each side it is the plain paired bootstrap."""
    from .experiments.paper import bootstrap_ci

    on, off = np.asarray(on, dtype=np.float64), np.asarray(off, dtype=np.float64)
    if on.ndim != 2 or off.ndim != 2 or on.shape[1] != off.shape[1]:
        raise ValueError(f"on {on.shape} and off {off.shape} must be (networks, seeds) on the same seeds")
    mean = float(on.mean() - off.mean())
    if on.shape[0] == off.shape[0] == 1:
        ci = bootstrap_ci(on[0] - off[0], resamples, seed, level)
    else:
        rng = np.random.default_rng(seed)
        e = on.shape[1]
        eps = rng.integers(0, e, (resamples, e))
        a = on[rng.integers(0, on.shape[0], (resamples, on.shape[0]))[:, :, None], eps[:, None, :]].mean(axis=(1, 2))
        b = off[rng.integers(0, off.shape[0], (resamples, off.shape[0]))[:, :, None], eps[:, None, :]].mean(axis=(1, 2))
        lo, hi = np.quantile(a - b, [(1 - level) / 2, 1 - (1 - level) / 2])
        ci = [float(lo), float(hi)]
    return {"paired_mean": mean, "ci95": ci, "networks_on": int(on.shape[0]), "networks_off": int(off.shape[0]),
            "on_lower": int((on.mean(axis=0) < off.mean(axis=0)).sum())}


def compare_summaries(on: str | Path, off: str | Path, arms: list[str]) -> dict:
    """Recipe against recipe from two `experiment paper` summaries flown on the same seeds (for example two
    ``--seed-set validation`` runs): per arm, :func:`recipe_difference` of their networks' burned cells."""
    import json

    a, b = (json.loads((Path(p) / "summary.json").read_text()) for p in (on, off))
    seeds_a, seeds_b = (s["seeds"] if "seeds" in s else ["paper", s.get("seed")] for s in (a, b))
    if seeds_a != seeds_b:
        raise ValueError(f"{on} and {off} were not flown on the same seeds")

    def by_net(s: dict, arm: str) -> np.ndarray:
        if arm not in s["arms"]:
            raise KeyError(f"arm {arm!r} is not in the summary; it has {sorted(s['arms'])}")
        x = s["arms"][arm]
        return np.asarray(x.get("burned_total_by_network", [x["burned_total"]]), dtype=np.float64)

    return {"on": str(on), "off": str(off), "seeds": seeds_a,
            "arms": {arm: recipe_difference(by_net(a, arm), by_net(b, arm)) for arm in arms}}


def main(argv: list[str] | None = None) -> int:
    """``python -m emberswarm.recipe ON_DIR OFF_DIR --arms hg,lambda_0.25 [--out FILE]``: prints (and writes)
    the JSON of :func:`compare_summaries`."""
    import argparse
    import json

    p = argparse.ArgumentParser(prog="python -m emberswarm.recipe", description=compare_summaries.__doc__)
    p.add_argument("on")
    p.add_argument("off")
    p.add_argument("--arms", default="hg")
    p.add_argument("--out")
    args = p.parse_args(argv)
    result = compare_summaries(args.on, args.off, [a for a in args.arms.split(",") if a])
    text = json.dumps(result, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
