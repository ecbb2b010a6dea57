"""Issue 43: every committed recipe interval recomputed with the crossed bootstrap (emberswarm.stats), the
episodes unchanged.  Writes the summaries back (and their report.md) and lists each interval before and after
in intervals_recomputed.json; `--docs` then replaces each old interval quoted in the documents by its new one.

    .venv/bin/python docs/results/issue43/recompute_intervals.py --docs
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from emberswarm.experiments.paper import replot
from emberswarm.recipe import compare_summaries, recipe_paired

ROOT = Path(__file__).resolve().parents[3]
RESULTS = ROOT / "docs" / "results"
DOCS = [ROOT / "docs" / "RESULTS.md", ROOT / "docs" / "COMMS.md", ROOT / "models" / "README.md", ROOT / "README.md"]


def _recipe_arms(summary: dict) -> dict:
    return {arm: list(p["ci95"]) for arm, p in summary.get("paired", {}).items() if p.get("networks", 1) > 1}


def recompute() -> list[dict]:
    changes = []
    for path in sorted(RESULTS.glob("**/summary.json")):
        s = json.loads(path.read_text())
        rel = str(path.relative_to(ROOT))
        if "lambda_study" in s and any("burned_total_by_network" in a for a in s["arms"].values()):
            before = _recipe_arms(s)
            after = _recipe_arms(replot(path.parent))
            changes += [{"file": rel, "arm": a, "what": "paired vs heuristic", "old": before[a], "new": after[a]}
                        for a in before]
        elif "conditions" in s:  # experiment link-train
            for cond, arms in s["conditions"].items():
                ref = np.asarray(arms[s["reference"]]["burned"], dtype=np.float64)
                heur = np.asarray(arms["heuristic"]["burned"], dtype=np.float64) if "heuristic" in arms else None
                for arm, a in arms.items():
                    if "burned_by_network" not in a:
                        continue
                    for key, r in (("recipe_minus_reference", ref), ("recipe_minus_heuristic", heur)):
                        if key in a and a[key] is not None and r is not None:
                            old = list(a[key]["ci95"])
                            a[key] = recipe_paired(a["burned_by_network"], r)
                            changes.append({"file": rel, "arm": f"{cond}/{arm}", "what": key, "old": old,
                                            "new": a[key]["ci95"]})
            path.write_text(json.dumps(s, indent=1))
    for path in sorted(RESULTS.glob("**/*-vs-*.json")):
        d = json.loads(path.read_text())
        new = compare_summaries(ROOT / d["on"], ROOT / d["off"], list(d["arms"]))
        new["on"], new["off"] = d["on"], d["off"]
        rel = str(path.relative_to(ROOT))
        for arm, v in d["arms"].items():
            if v["networks_on"] > 1 or v["networks_off"] > 1:
                changes.append({"file": rel, "arm": arm, "what": "recipe difference", "old": v["ci95"],
                                "new": new["arms"][arm]["ci95"]})
        path.write_text(json.dumps(new, indent=1) + "\n")
    return changes


def _fmt(v: float) -> str:
    return f"{v:+.0f}".replace("-", "−")


def rewrite_docs(changes: list[dict]) -> list[dict]:
    """Each old interval, as the documents print it ("[−648, −175]"), replaced by its new one where it occurs."""
    done = []
    texts = {p: p.read_text() for p in DOCS}
    for c in changes:
        old = f"[{_fmt(c['old'][0])}, {_fmt(c['old'][1])}]"
        new = f"[{_fmt(c['new'][0])}, {_fmt(c['new'][1])}]"
        if old == new:
            continue
        for p, t in texts.items():
            if old in t:
                texts[p] = t.replace(old, new)
                done.append({"doc": str(p.relative_to(ROOT)), "old": old, "new": new, "count": t.count(old)})
    for p, t in texts.items():
        p.write_text(t)
    return done


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--docs", action="store_true", help="also replace the old intervals in the documents")
    args = ap.parse_args()
    changes = recompute()
    out = {"command": ".venv/bin/python docs/results/issue43/recompute_intervals.py" + (" --docs" if args.docs else ""),
           "intervals": changes}
    if args.docs:
        out["documents"] = rewrite_docs(changes)
    (Path(__file__).parent / "intervals_recomputed.json").write_text(json.dumps(out, indent=1) + "\n")
    for c in changes:
        print(f"{c['file']} {c['arm']}: {c['old']} -> {c['new']}")


if __name__ == "__main__":
    main()
