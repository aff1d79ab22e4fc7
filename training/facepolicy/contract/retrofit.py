"""Changing the loop of a model folder that is already exported, with no checkpoint: a command
adds its files and manifest fields to a copy of the folder, the golden stream is run again with
the same audio and noise through the changed loop, the hashes are taken anew and the copy
replaces the output folder only once a reader accepts it. Used by `closure-probe` (closure
guidance) and `articulate` (articulation gain), which leave the model's three graphs byte for
byte, by `distill-encoder`, which replaces the audio encoder's graph, and by `quantize`, which
rounds the perception's and the denoiser's weights."""
from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Callable


def at_current_schema(m: dict, contract) -> dict:
    """A copy of manifest `m` at the schema this code writes (schema-1 fields renamed)."""
    from .manifest import SCHEMA_VERSION

    m = json.loads(json.dumps(m))
    if m["schema_version"] == 1:
        m["scheduler"]["ddim_steps"] = m["scheduler"].pop("default_steps")
        m["windows"]["lookahead_samples"] = contract.lookahead_samples
    m["schema_version"] = SCHEMA_VERSION
    return m


def corpora_of(data: str, data_mix: str | None) -> list[str]:
    """`data` and the corpora of `data_mix` ("path=share,...")."""
    return [data] + [part.rpartition("=")[0] for part in (data_mix or "").split(",") if part]


def credit_corpora(folder: Path, learned: str, data: str, data_mix: str | None) -> None:
    """Appends to the folder's NOTICE, once each, the NOTICE of every corpus a graph learned
    from (`data` and the corpora of `data_mix`, as "path=share,..."): their credits travel with
    it. `learned` opens each credit, e.g. "closure.onnx was fitted on"."""
    for notice in (Path(c) / "NOTICE" for c in corpora_of(data, data_mix)):
        if notice.is_file() and notice.read_text().strip() not in (folder / "NOTICE").read_text():
            with open(folder / "NOTICE", "a") as f:
                f.write(f"\n{learned} {notice.parent.name}:\n\n{notice.read_text()}")


def rewrite_model_folder(src: Path, out: Path, change: Callable[[Path], dict], threads: int = 1,
                         changed_graphs: tuple[str, ...] = ()) -> None:
    """Copies model folder `src`, lets `change(copy)` write its files into the copy and return the
    new manifest (without `files`), re-runs the golden stream (and the cases of the graphs that
    `change` replaced, `changed_graphs`), and puts the copy at `out`."""
    from .golden import rerun_golden_stream
    from .manifest import folder_hashes, read_manifest
    from .runtimes import OnnxRuntime
    from ..files import replace_folder

    tmp = out.with_name(out.name + ".tmp-rewrite")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        shutil.copytree(src, tmp)
        manifest = change(tmp)
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
        rerun_golden_stream(tmp, OnnxRuntime(tmp, threads=threads, verify=False), changed_graphs)
        manifest["files"] = folder_hashes(tmp)
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
        read_manifest(tmp)  # every hash and field as a reader checks them
        replace_folder(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
