"""Write models/README.md for a policy trained with `emberswarm train` (what, how, and its checksum).

    python -m trainer.model_card RUN_DIR models/hg-madqn.safetensors "emberswarm train ..."
"""

from __future__ import annotations

import csv
import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

SHA_PREFIX = "sha256: "


def sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def recorded_sha256(readme: str | Path) -> str:
    """The checksum line of a model card."""
    for line in Path(readme).read_text().splitlines():
        line = line.strip().strip("`- ")
        if line.startswith(SHA_PREFIX):
            return line[len(SHA_PREFIX):].strip("` ")
    raise ValueError(f"{readme} has no '{SHA_PREFIX}' line")


def write_model_card(run_dir: str | Path, model_path: str | Path, command: str) -> Path:
    run_dir, model_path = Path(run_dir), Path(model_path)
    model_path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(run_dir / "policy.safetensors", model_path)
    rows = list(csv.DictReader((run_dir / "train_log.csv").open()))
    wall = sum(float(r["wall_s"]) for r in rows)
    last = rows[-1]
    tail = rows[-5:]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    card = model_path.parent / "README.md"
    card.write_text(f"""# Shipped policy: `{model_path.name}`

The shared Q-network (MLP 54 -> 1024 -> 512 -> 8, ReLU) that `emberswarm sim --algo hg` and
`--algo rl` load when no `--policy` is given.  Weights only (safetensors, float32); loads with numpy.

- command: `{command}`
- code commit: `{commit}` (the model was trained at this commit; the training loop is `trainer/train.py`)
- episodes: {len(rows)}, gradient updates: {last['updates']}, final epsilon: {last['epsilon']}
- wall time: {wall / 60:.1f} min on the 2-core CPU development machine (shared with other work)
- final episode return (mean cumulative reward per drone): {last['return']}; mean of the last
  {len(tail)} episodes: {sum(float(r['return']) for r in tail) / len(tail):.2f}
- {SHA_PREFIX}`{sha256(model_path)}`

The full training log is `train_log.csv` beside this file and the curve `training_curve.png`.
""")
    for name in ("train_log.csv", "training_curve.png"):
        if (run_dir / name).exists():
            shutil.copyfile(run_dir / name, model_path.parent / name)
    return card


if __name__ == "__main__":
    print(write_model_card(sys.argv[1], sys.argv[2], sys.argv[3]))
