"""JSON results written whole or not at all: a reader (a sweep's next step, a watching script) never sees
half a file.  Every summary.json and results file of the face goes through here."""

from __future__ import annotations

import json
import os
from pathlib import Path


def write_json(path: str | Path, data: dict) -> None:
    """``data`` as indented JSON at ``path`` (its folder made), through a temporary file and an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)
