"""Result files: written atomically (a reader never sees a half-written one), and their names."""
from __future__ import annotations

import json
import os
import shutil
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


def replace_folder(tmp: Path, out: Path) -> None:
    """Put the finished folder `tmp` in place of `out`: the old one is moved aside first and
    removed only once the new one stands, so no moment leaves `out` half-written."""
    old = out.with_name(out.name + ".old")
    if out.exists():
        if old.exists():
            shutil.rmtree(old)
        os.replace(out, old)
    os.replace(tmp, out)
    if old.exists():
        shutil.rmtree(old)
