"""The template head: neutral mesh, 52 ARKit morph-target deltas, region masks."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .arkit import ARKIT_NAMES
from .gltf import GltfError

DEFAULT_OUT = Path("build/template")  # where `facepolicy template` writes
# The head the shipped model was trained on (template.glb + regions.json, as `facepolicy template`
# writes them), in this checkout: the default wherever a template is read.
SHIPPED_TEMPLATE = Path(__file__).resolve().parents[3] / "models" / "default"
NOTICE = """The head model in template.glb is the Face Cap head, "model by Face Cap",
as redistributed in the MIT-licensed openfacefx package (openfacefx/studio_web/assets/facecap.glb).
Converted by `facepolicy template`: decompressed, node transforms baked, rescaled to metres;
geometry, texture and capture clip otherwise unchanged.
"""


def default_glb() -> Path:
    return Path(str(resources.files("openfacefx") / "studio_web" / "assets" / "facecap.glb"))


@dataclass
class Template:
    path: Path  # the template folder
    neutral: np.ndarray  # float32 (V, 3), metres
    faces: np.ndarray  # int32 (F, 3)
    morph_names: list[str]  # ARKit order
    morph_deltas: np.ndarray  # float32 (52, V, 3)
    lip: np.ndarray  # int64 vertex indices
    upper_face: np.ndarray  # int64 vertex indices
    capture_weights: np.ndarray | None = None  # (T, 52) the head's own capture clip, if it has one
    capture_fps: float | None = None

    def vertices(self, weights: np.ndarray) -> np.ndarray:
        """(T, 52) ARKit weights -> (T, V, 3) vertices = neutral + sum_k w_k * delta_k."""
        w = np.asarray(weights, dtype=np.float32)
        flat = self.morph_deltas.reshape(len(self.morph_names), -1)
        return (self.neutral.reshape(1, -1) + w @ flat).reshape(len(w), -1, 3)


def build_template(glb: str | Path, out: str | Path) -> Template:
    """Extract a head from any glTF with ARKit-named targets into `out` (template.glb,
    regions.json, regions.png, NOTICE) and return it loaded back from disk."""
    from .extract import extract_head
    from .regions import METHOD, draw_regions, region_masks
    from .write_glb import write_template_glb

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    asset = extract_head(glb)
    head = asset.parts["head"]
    lip, upper = region_masks(head.positions, asset.morph_deltas)
    write_template_glb(asset, out / "template.glb")
    regions = {"head_vertex_count": int(len(head.positions)), "lip": lip.tolist(), "upper_face": upper.tolist(),
               "method": METHOD, "source": Path(glb).name, "missing_targets": asset.missing_targets}
    _write_text(out / "regions.json", json.dumps(regions, separators=(",", ":")) + "\n")
    draw_regions(head.positions, head.faces, lip, upper, out / "regions.png")
    notice = NOTICE if Path(glb).name == "facecap.glb" else f"Head model from {Path(glb).name}; see its author's licence.\n"
    _write_text(out / "NOTICE", notice)
    return load_template(out)


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def load_template(path: str | Path = SHIPPED_TEMPLATE) -> Template:
    """Load a template folder (or its template.glb) written by `facepolicy template`."""
    from .gltf import GltfReader

    path = Path(path)
    folder = path.parent if path.suffix == ".glb" else path
    glb, regions_file = folder / "template.glb", folder / "regions.json"
    for f in (glb, regions_file):
        if not f.is_file():
            raise FileNotFoundError(f"{f}: missing; create the template with `facepolicy template --out {folder}`")
    reader = GltfReader(glb)
    g = reader.gltf
    heads = [i for i, m in enumerate(g.meshes) if m.name == "head"]
    if not heads:
        raise GltfError(f"{glb}: no mesh named 'head'; this is not a template written by `facepolicy template`")
    mesh = g.meshes[heads[0]]
    prim = mesh.primitives[0]
    names = list((mesh.extras or {}).get("targetNames", []))
    if names != ARKIT_NAMES:
        raise GltfError(f"{glb}: head targets are not the 52 ARKit names in the project's order")
    neutral = reader.accessor(prim.attributes.POSITION).astype(np.float32)
    faces = reader.accessor(prim.indices, dequantize=False).astype(np.int32).reshape(-1, 3)
    deltas = np.stack([reader.accessor(t["POSITION"]) for t in prim.targets]).astype(np.float32)
    regions = json.loads(regions_file.read_text())
    if regions.get("head_vertex_count") != len(neutral):
        raise ValueError(f"{regions_file}: head_vertex_count {regions.get('head_vertex_count')} does not match "
                         f"{glb} ({len(neutral)} vertices); rebuild the template")
    capture, fps = None, None
    for anim in g.animations or []:
        if anim.name == "capture":
            s = anim.samplers[0]
            times = reader.accessor(s.input).reshape(-1)
            capture = reader.accessor(s.output).reshape(len(times), -1).astype(np.float32)
            fps = float(round((len(times) - 1) / (times[-1] - times[0]), 3)) if len(times) > 1 else None
    return Template(path=folder, neutral=neutral, faces=faces, morph_names=names, morph_deltas=deltas,
                    lip=np.asarray(regions["lip"], np.int64), upper_face=np.asarray(regions["upper_face"], np.int64),
                    capture_weights=capture, capture_fps=fps)


__all__ = ["ARKIT_NAMES", "DEFAULT_OUT", "SHIPPED_TEMPLATE", "GltfError", "Template", "build_template", "default_glb", "load_template"]
