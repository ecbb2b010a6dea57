"""Issue 43: the coverage of the recipe intervals on synthetic crossed data, for several designs.

Differences d[i, j] = a_i + b_j + e_ij (network effect SD `sd_net`, per-seed paired SD `sd_seed`, interaction SD
`sd_cell`), true mean 0; a recipe against a recipe shares the seed effect.  The share of 400 draws whose 95 %
interval holds 0, for the crossed bootstrap (emberswarm.stats) and for the interval used before issue 43.

    .venv/bin/python docs/results/issue43/coverage.py
"""

import json
from pathlib import Path

import numpy as np

from emberswarm.stats import difference_ci, hierarchical_ci, independent_seeds_ci

DRAWS, RESAMPLES = 400, 1000
DESIGNS = [  # (networks, seeds, sd_net, sd_seed, sd_cell)
    (5, 100, 80, 900, 300), (5, 200, 80, 900, 300), (3, 20, 80, 900, 300), (5, 100, 300, 900, 300),
    (5, 100, 0, 900, 300)]


def table(rng, k, e, sd_net, seed_effect, sd_cell):
    return rng.normal(0, sd_net, (k, 1)) + seed_effect[None, :] + rng.normal(0, sd_cell, (k, e))


def main() -> None:
    rows = []
    for k, e, sd_net, sd_seed, sd_cell in DESIGNS:
        rng = np.random.default_rng(43)
        hits = {"crossed": 0, "before_issue_43": 0, "recipe_vs_recipe_crossed": 0}
        for d in range(DRAWS):
            shared = rng.normal(0, sd_seed, e)
            x = table(rng, k, e, sd_net, shared, sd_cell)
            for name, ci in (("crossed", hierarchical_ci), ("before_issue_43", independent_seeds_ci)):
                lo, hi = ci(x, resamples=RESAMPLES, seed=d)
                hits[name] += lo <= 0 <= hi
            other = table(rng, 3, e, sd_net, shared - rng.normal(0, sd_seed / 2, e), sd_cell)
            lo, hi = difference_ci(x, other, resamples=RESAMPLES, seed=d)
            hits["recipe_vs_recipe_crossed"] += lo <= 0 <= hi
        rows.append({"networks": k, "seeds": e, "sd_net": sd_net, "sd_seed": sd_seed, "sd_cell": sd_cell,
                     **{name: h / DRAWS for name, h in hits.items()}})
        print(rows[-1])
    out = {"command": ".venv/bin/python docs/results/issue43/coverage.py", "draws": DRAWS, "resamples": RESAMPLES,
           "level": 0.95, "designs": rows}
    (Path(__file__).parent / "coverage.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
