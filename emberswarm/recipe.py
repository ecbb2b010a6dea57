"""A recipe (a config plus a collect mode) is trained with several training seeds: it is reported as the
mean over its networks, with an interval that includes their spread (issue 24, docs/RESULTS.md).

``--policies DIR`` names a recipe: every ``*.safetensors`` in DIR, or every ``DIR/*/policy.safetensors``
(a folder of `emberswarm train --out` runs).  A file names a recipe of one network.

The interval is the crossed bootstrap of emberswarm.stats: networks (training seeds) and episode seeds
resampled jointly, one set of seeds shared by every drawn network, since every network flew the same fires.
With one network it is the plain episode bootstrap, so one network's numbers are what they always were.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .stats import difference_ci, hierarchical_ci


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


def recipe_paired(burned: np.ndarray, reference: np.ndarray) -> dict:
    """The recipe's burned cells (K networks x E seeds) against the reference's (E,) on the same seeds."""
    burned = np.asarray(burned, dtype=np.float64)
    diff = burned - np.asarray(reference, dtype=np.float64)[None, :]
    per_net = diff.mean(axis=1)
    return {"mean": float(diff.mean()), "ci95": hierarchical_ci(diff), "networks": int(diff.shape[0]),
            "n": int(diff.shape[1]), "per_network_mean": [float(v) for v in per_net],
            "spread": [float(per_net.min()), float(per_net.max())],
            "lower_than_reference": int((diff.mean(axis=0) < 0).sum())}


def recipe_difference(on: np.ndarray, off: np.ndarray) -> dict:
    """Recipe ``on`` (K1 networks x E seeds) against recipe ``off`` (K2 x E) on the same seeds: the difference of
    the recipes' means and its crossed interval (emberswarm.stats.difference_ci)."""
    on, off = np.asarray(on, dtype=np.float64), np.asarray(off, dtype=np.float64)
    ci = difference_ci(on, off)
    return {"paired_mean": float(on.mean() - off.mean()), "ci95": ci, "networks_on": int(on.shape[0]),
            "networks_off": int(off.shape[0]), "on_lower": int((on.mean(axis=0) < off.mean(axis=0)).sum())}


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
