"""Ship the policies trained with `emberswarm train`: pick the median of the training seeds, copy it into
models/, keep every seed's log, and write models/README.md (what, how, the spread, the checksums).

    python -m trainer.model_card --hg RUN RUN RUN --rl RUN RUN RUN --command "emberswarm train ..."
    python -m trainer.model_card --hg RUN RUN RUN --hg-validation VAL/summary.json --command "..."

With ``--hg-validation`` (or ``--rl-validation``) the network shipped is the one whose mean burned cells on
the validation set lie closest to the recipe's median (issue 24): VAL is `experiment paper --seed-set
validation --policies DIR` over the runs.  Without ``--rl`` the shipped pure-MADQN file and its section stay.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import shutil
import subprocess
from pathlib import Path

from agent.qnetwork import NumpyQNetwork

MODELS = Path(__file__).resolve().parent.parent / "models"
SHA_PREFIX = "sha256"
SHIPPED = {"hg": ("hg-madqn.safetensors", "eval_burned_hg",
                  "HG-MADQN (collected with Algorithm 1, collect = hg; flown with the [fusion] defaults)"),
           "rl": ("madqn.safetensors", "eval_burned_rl", "pure MADQN (collect = rl)")}


def sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def recorded_sha256(readme: str | Path, name: str = "hg-madqn.safetensors") -> str:
    """The checksum line ``sha256 NAME: `HEX``` of a model card."""
    prefix = f"{SHA_PREFIX} {name}: "
    for line in Path(readme).read_text().splitlines():
        line = line.strip().strip("- ")
        if line.startswith(prefix):
            return line[len(prefix):].strip("` ")
    raise ValueError(f"{readme} has no '{prefix}' line")


def read_log(run: Path) -> list[dict]:
    return list(csv.DictReader((run / "train_log.csv").open()))


def evaluations(rows: list[dict], key: str) -> list[tuple[int, float]]:
    return [(int(r["episode"]), float(r[key])) for r in rows if r.get(key)]


def median_run(runs: list[Path], key: str) -> Path:
    """The run whose last evaluation is the median of the runs' last evaluations (lower middle if even)."""
    last = sorted((evaluations(read_log(r), key)[-1][1], str(r)) for r in runs)
    return Path(last[(len(last) - 1) // 2][1])


def closest_to_median(burned_by_network: dict[str, float]) -> str:
    """The network whose mean burned cells lie closest to the recipe's median (the lower one on a tie)."""
    values = sorted(burned_by_network.values())
    median = (values[(len(values) - 1) // 2] + values[len(values) // 2]) / 2
    return min(burned_by_network, key=lambda name: (abs(burned_by_network[name] - median), burned_by_network[name]))


def validation_means(summary_path: Path, kind: str, arm: str | None = None) -> dict[str, float]:
    """Each network's mean burned cells on the validation set, keyed by its run folder (or file): from an
    `experiment paper --seed-set validation` summary (the arm ``kind``), or from an `emberswarm evaluate`
    summary (its arm ``arm``)."""
    s = json.loads(Path(summary_path).read_text())
    if isinstance(s.get("seed_set"), dict):  # emberswarm evaluate
        if s["seed_set"]["name"] != "validation":
            raise ValueError(f"{summary_path} was not flown on the validation set ({s['seed_set']['name']!r})")
        a = s["arms"][arm or kind]
        return {str(Path(n["path"]).parent if Path(n["path"]).name == "policy.safetensors" else Path(n["path"])):
                sum(b) / len(b) for n, b in zip(a["networks"], a["burned_total_by_network"], strict=True)}
    if s.get("seed_set") != "validation":
        raise ValueError(f"{summary_path} was not flown on the validation set (seed_set = {s.get('seed_set')!r})")
    nets = s.get("networks", {}).get(kind) or [s["policy" if kind == "hg" else "rl_policy"]]
    arm = s["arms"][kind]
    by_net = arm["burned_total_by_network"] if "burned_total_by_network" in arm else [arm["burned_total"]]
    return {str(Path(n).parent if Path(n).name == "policy.safetensors" else Path(n)): sum(b) / len(b)
            for n, b in zip(nets, by_net, strict=True)}


def ship(kind: str, runs: list[Path], models: Path = MODELS, validation: Path | None = None,
         arm: str | None = None) -> dict:
    name, key, _ = SHIPPED[kind]
    means = validation_means(validation, kind, arm) if validation else None
    chosen = Path(closest_to_median(means)) if means else median_run(runs, key)
    if chosen not in runs:
        raise ValueError(f"the validation summary's networks {sorted(means)} are not the runs {runs}")
    models.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(chosen / "policy.safetensors", models / name)
    stem = name.removesuffix(".safetensors")
    shutil.copyfile(chosen / "train_log.csv", models / f"{stem}.train_log.csv")
    if (chosen / "training_curve.png").exists():
        shutil.copyfile(chosen / "training_curve.png", models / f"{stem}.training_curve.png")
    seeds = []
    for run in runs:
        rows = read_log(run)
        if run.resolve().is_relative_to(models.resolve()):  # a run kept in models/ (recipes/) has its log there
            log = run.resolve().relative_to(models.resolve()) / "train_log.csv"
        else:
            log = Path("runs") / run.name / "train_log.csv"
            (models / log).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(run / "train_log.csv", models / log)
        ev = evaluations(rows, key)
        heur = evaluations(rows, "eval_burned_heuristic")
        seeds.append({"run": run.name, "first": ev[0], "last": ev[-1], "heuristic": heur[-1][1] if heur else None,
                      "wall_min": sum(float(r["wall_s"]) for r in rows) / 60, "updates": int(rows[-1]["updates"]),
                      "chosen": run == chosen, "log": str(log)})
    return {"kind": kind, "name": name, "key": key, "chosen": chosen.name, "seeds": seeds,
            "sha256": sha256(models / name), "validation": {Path(k).name: v for k, v in (means or {}).items()},
            "validation_file": str(validation) if validation else None, "arm": arm}


def card(shipped: list[dict], command: str, commit: str | None = None, kept: str = "") -> str:
    commit = commit or subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                      text=True).stdout.strip()
    net = NumpyQNetwork.load(MODELS / shipped[0]["name"])
    widths = " -> ".join(str(w) for w in (net.obs_dim, *net.hidden, net.n_actions))
    lines = ["# Shipped policies", "",
             f"Two shared Q-networks (MLP {widths} for `hg-madqn.safetensors`, ReLU; weights only, safetensors "
             "float32, loaded with numpy). `--algo hg` loads `hg-madqn.safetensors` and `--algo rl` loads "
             "`madqn.safetensors` when no `--policy` is given. Each recipe was trained with "
             f"{len(shipped[0]['seeds'])} training seeds; the one shipped is the network whose mean burned cells on "
             "the validation set (core.seeds) lie closest to "
             "its recipe's median where a validation summary is named below, otherwise the median of them by "
             "its last greedy evaluation (burned cells, mean of `train`'s evaluation seeds).", "",
             f"- command: `{command}` with `--seed " + "|".join(str(k + 1) for k in range(len(shipped[0]["seeds"])))
             + "`",
             f"- code commit: `{commit}` (the training loop as the runs were started); the loop is "
             "`trainer/train.py`", ""]
    for s in shipped:
        _, key, what = SHIPPED[s["kind"]]
        stem = s["name"].removesuffix(".safetensors")
        lines += [f"## `{s['name']}`: {what}", "",
                  f"Log `{stem}.train_log.csv`, curve `{stem}.training_curve.png`; every seed's log: "
                  + ", ".join(f"`{r['log']}`" for r in s["seeds"]) + ".", ""]
        if s.get("validation_file"):
            flown = "as the λ fusion" if s["kind"] == "hg" else "alone (λ = 1)"
            if s.get("arm"):
                flown = f"in the arm `{s['arm']}`"
            lines += [f"Validation: `{s['validation_file']}` (mean burned cells of each network {flown}).", ""]
        lines += [f"| run | first evaluation (episode: {key}) | last evaluation | heuristic, same seeds | "
                  "updates | episodes' time (min, wall_s summed) | validation (mean burned) | shipped |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in s["seeds"]:
            val = s.get("validation", {}).get(r["run"])
            lines.append(f"| {r['run']} | {r['first'][0]}: {r['first'][1]:.0f} | {r['last'][0]}: {r['last'][1]:.0f} "
                         f"| {r['heuristic']:.0f} | {r['updates']} | {r['wall_min']:.1f} | "
                         f"{'' if val is None else f'{val:.0f}'} | {'yes' if r['chosen'] else ''} |")
        last = sorted(r["last"][1] for r in s["seeds"])
        lines += ["", f"Spread of the last evaluation over the seeds: {last[0]:.0f} to {last[-1]:.0f} "
                  f"(median {last[(len(last) - 1) // 2]:.0f}).", "", f"- {SHA_PREFIX} {s['name']}: `{s['sha256']}`", ""]
    return "\n".join(lines) + (("\n" + kept) if kept else "")


def kept_section(readme: Path, name: str) -> str:
    """The card's section of ``name`` as it stands (kept when that policy is not shipped anew)."""
    text = readme.read_text()
    start = text.index(f"## `{name}`")
    nxt = text.find("\n## ", start + 1)
    return text[start:] if nxt < 0 else text[start:nxt + 1]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m trainer.model_card", description=__doc__)
    p.add_argument("--hg", nargs="+", type=Path, required=True, help="run folders trained with --collect hg")
    p.add_argument("--rl", nargs="+", type=Path, help="run folders trained with --collect rl (default: keep the "
                                                       "shipped madqn.safetensors and its section)")
    p.add_argument("--hg-validation", type=Path, help="experiment paper --seed-set validation --policies DIR "
                                                      "summary.json over the --hg runs: ship the closest to the median")
    p.add_argument("--rl-validation", type=Path, help="the same for the --rl runs (--rl-policies DIR)")
    p.add_argument("--hg-arm", help="with an `emberswarm evaluate` summary as --hg-validation: the arm to rank by")
    p.add_argument("--rl-arm", help="the same for --rl-validation")
    p.add_argument("--command", required=True, help="the training command, for the card")
    p.add_argument("--extra", type=Path, help="a markdown file appended to the card (timings, comparisons)")
    p.add_argument("--commit", help="the commit the runs were trained at (default: HEAD)")
    args = p.parse_args(argv)
    kept = "" if args.rl else kept_section(MODELS / "README.md", SHIPPED["rl"][0])
    extra = args.extra.read_text() if args.extra else ""
    shipped = [ship("hg", args.hg, validation=args.hg_validation, arm=args.hg_arm)]
    if args.rl:
        shipped.append(ship("rl", args.rl, validation=args.rl_validation, arm=args.rl_arm))
    text = card(shipped, args.command, args.commit, kept)
    if extra:
        text += "\n" + extra
    (MODELS / "README.md").write_text(text)
    print(MODELS / "README.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
