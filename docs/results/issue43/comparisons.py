"""Issue 43: the paired comparisons between arms that docs/RESULTS.md quotes, from the evaluate summaries
(the crossed interval of emberswarm.evaluate.compare; every pair flew the same seeds).

    .venv/bin/python docs/results/issue43/comparisons.py
"""

import json
from pathlib import Path

from emberswarm.evaluate import compare

HERE = Path(__file__).parent
PAIRS = {  # (summary folder, arm) against (summary folder, arm)
    "validation": [
        (("validation_hg", "bf16_score_1"), ("validation_hg", "bf16_alone")),
        (("validation_hg", "bf16_score_1"), ("validation_hg", "bf16_coin_0.5")),
        (("validation_hg", "bf16_coin_0.5"), ("validation_hg", "bf16_alone")),
        (("validation_hg", "bf16_score_1"), ("validation_hg", "fp32_rl_alone")),
        (("validation_hg", "bf16_coin_0.5"), ("validation_hg", "fp32_coin_0.5")),
        (("validation_hg", "bf16_alone"), ("validation_hg", "fp32_alone")),
        (("validation_hg", "bf16_score_1"), ("validation_rl", "bf16_rl_alone")),
    ],
    "final_test": [
        (("final_test_hg", "shipped"), ("final_test_hg", "network_alone")),
        (("final_test_hg", "shipped"), ("final_test_rl", "pure_madqn")),
        (("final_test_hg", "network_alone"), ("final_test_rl", "pure_madqn")),
    ],
}


def main() -> None:
    out = {"command": ".venv/bin/python docs/results/issue43/comparisons.py"}
    for group, pairs in PAIRS.items():
        rows = []
        for (fa, a), (fb, b) in pairs:
            pa, pb = HERE / fa / "summary.json", HERE / fb / "summary.json"
            if not (pa.exists() and pb.exists()):
                continue
            sa, sb = json.loads(pa.read_text()), json.loads(pb.read_text())
            rows.append({"on": f"{fa}/{a}", "off": f"{fb}/{b}", **compare(sa, a, b, sb)})
            print(group, rows[-1]["on"], "-", rows[-1]["off"], round(rows[-1]["paired_mean"]),
                  [round(v) for v in rows[-1]["ci95"]])
        out[group] = rows
    (HERE / "comparisons.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
