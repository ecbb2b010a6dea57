"""Ship the policies trained with `emberswarm train`: pick the median of the training seeds, copy it into
models/, keep every seed's log, and write models/README.md (what, how, the spread, the checksums).

    python -m trainer.model_card --hg RUN RUN RUN --rl RUN RUN RUN --command "emberswarm train ..."
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import shutil
import subprocess
from pathlib import Path

from agent.qnetwork import NumpyQNetwork

MODELS = Path(__file__).resolve().parent.parent / "models"
SHA_PREFIX = "sha256"
SHIPPED = {"hg": ("hg-madqn.safetensors", "eval_burned_hg", "HG-MADQN, Algorithm 1 (collect = hg, lambda = 0.5)"),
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


def ship(kind: str, runs: list[Path], models: Path = MODELS) -> dict:
    name, key, _ = SHIPPED[kind]
    chosen = median_run(runs, key)
    models.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(chosen / "policy.safetensors", models / name)
    stem = name.removesuffix(".safetensors")
    shutil.copyfile(chosen / "train_log.csv", models / f"{stem}.train_log.csv")
    if (chosen / "training_curve.png").exists():
        shutil.copyfile(chosen / "training_curve.png", models / f"{stem}.training_curve.png")
    seeds = []
    for run in runs:
        rows = read_log(run)
        keep = models / "runs" / run.name
        keep.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(run / "train_log.csv", keep / "train_log.csv")
        ev = evaluations(rows, key)
        heur = evaluations(rows, "eval_burned_heuristic")
        seeds.append({"run": run.name, "first": ev[0], "last": ev[-1], "heuristic": heur[-1][1] if heur else None,
                      "wall_min": sum(float(r["wall_s"]) for r in rows) / 60, "updates": int(rows[-1]["updates"]),
                      "chosen": run == chosen})
    return {"kind": kind, "name": name, "key": key, "chosen": chosen.name, "seeds": seeds,
            "sha256": sha256(models / name)}


def card(shipped: list[dict], command: str, commit: str | None = None) -> str:
    commit = commit or subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                      text=True).stdout.strip()
    net = NumpyQNetwork.load(MODELS / shipped[0]["name"])
    widths = " -> ".join(str(w) for w in (net.obs_dim, *net.hidden, net.n_actions))
    lines = ["# Shipped policies", "",
             f"Two shared Q-networks (MLP {widths}, ReLU; weights only, safetensors float32, loaded with "
             "numpy). `--algo hg` loads `hg-madqn.safetensors` and `--algo rl` loads `madqn.safetensors` when no "
             "`--policy` is given. Each was trained with 3 training seeds; the one shipped is the median of the "
             "three by its last greedy evaluation (burned cells, mean of the evaluation seeds of `train`, which "
             "no training episode and no `experiment paper` episode uses).", "",
             f"- command: `{command}` with `--collect hg|rl --seed 1|2|3 --out runs/train/<collect>-seed<S>`",
             f"- code commit: `{commit}` (the training loop as the runs were started); the loop is `trainer/train.py`, "
             "the options `scenarios/train.toml`", ""]
    for s in shipped:
        _, key, what = SHIPPED[s["kind"]]
        stem = s["name"].removesuffix(".safetensors")
        lines += [f"## `{s['name']}`: {what}", "",
                  f"Log `{stem}.train_log.csv`, curve `{stem}.training_curve.png`; every seed's log in `runs/`.", "",
                  f"| run | first evaluation (episode: {key}) | last evaluation | heuristic, same seeds | "
                  "updates | wall (min) | shipped |", "|---|---|---|---|---|---|---|"]
        for r in s["seeds"]:
            lines.append(f"| {r['run']} | {r['first'][0]}: {r['first'][1]:.0f} | {r['last'][0]}: {r['last'][1]:.0f} "
                         f"| {r['heuristic']:.0f} | {r['updates']} | {r['wall_min']:.1f} | "
                         f"{'yes' if r['chosen'] else ''} |")
        last = sorted(r["last"][1] for r in s["seeds"])
        lines += ["", f"Spread of the last evaluation over the seeds: {last[0]:.0f} to {last[-1]:.0f} "
                  f"(median {last[(len(last) - 1) // 2]:.0f}).", "", f"- {SHA_PREFIX} {s['name']}: `{s['sha256']}`", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m trainer.model_card", description=__doc__)
    p.add_argument("--hg", nargs="+", type=Path, required=True, help="run folders trained with --collect hg")
    p.add_argument("--rl", nargs="+", type=Path, required=True, help="run folders trained with --collect rl")
    p.add_argument("--command", required=True, help="the training command, for the card")
    p.add_argument("--extra", type=Path, help="a markdown file appended to the card (timings, comparisons)")
    p.add_argument("--commit", help="the commit the runs were trained at (default: HEAD)")
    args = p.parse_args(argv)
    shipped = [ship("hg", args.hg), ship("rl", args.rl)]
    text = card(shipped, args.command, args.commit)
    if args.extra:
        text += "\n" + args.extra.read_text()
    (MODELS / "README.md").write_text(text)
    print(MODELS / "README.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
