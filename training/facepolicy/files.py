"""Result files: written atomically (a reader never sees a half-written one), and their names."""
from __future__ import annotations

import json
import os
from pathlib import Path

# What `facepolicy train` writes beside its checkpoints; `facepolicy export` embeds it as the
# manifest's `training` block.
TRAINING_INFO = "training-info.json"


def write_json_atomic(path: str | Path, data) -> Path:
    """`data` as indented JSON at `path` (its folder made), through a temporary file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, path)
    return path
