"""Closure guidance (docs/model-contract.md §6a): after each policy step, the loop pulls the lips
toward a sealed-lips pose on the frames where the model's closure detector (its viseme head's
/p b m/ probability) hears a bilabial. The diffusion sample hedges on short closures; the head,
trained on the same audio features with a classification loss, commits where the sample does not.

The pose file holds, per vertex, the sealed position and a weight: 1 on the lips, 0 away from the
mouth, smooth in between, so the pull never tears the mesh at a region's edge."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

POSE_FILE = "closure.bin"
GRAPH = "closure"
VISEME = "PP"
# The weight rises from 0 to 1 as a vertex's share of mouthPucker's largest displacement goes
# from WEIGHT_FROM to WEIGHT_TO: mouthPucker moves the lips alone (it also defines regions.lip, at 0.5).
WEIGHT_MORPH, WEIGHT_FROM, WEIGHT_TO = "mouthPucker", 0.15, 0.45


@dataclass(frozen=True)
class ClosureRange:
    """Guidance strength g = clamp((p - lo) / (hi - lo), 0, 1) for detector probability p."""
    lo: float
    hi: float

    def __post_init__(self):
        if not (0.0 <= self.lo < self.hi <= 1.0):
            raise ValueError(f"closure guidance needs 0 <= from < to <= 1, got from {self.lo}, to {self.hi}")

    def strength(self, p: np.ndarray) -> np.ndarray:
        return np.clip((np.asarray(p, np.float32) - np.float32(self.lo)) / np.float32(self.hi - self.lo),
                       0.0, 1.0).astype(np.float32)


def guide_frames(frames: np.ndarray, p: np.ndarray, pose: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """frames (N, V, 3) pulled toward the sealed lips by g(p[n]) * w_v; pose (V, 4) = sealed xyz, w."""
    if not np.all(np.isfinite(p)):
        raise ValueError(f"the closure detector gave non-finite probabilities {np.asarray(p)}: the model is broken "
                         "(re-export it)")
    g = ClosureRange(lo, hi).strength(p)
    sealed, w = pose[:, :3].astype(np.float32), pose[:, 3].astype(np.float32)
    frames = np.asarray(frames, np.float32)
    return (frames + (g[:, None, None] * w[None, :, None]) * (sealed[None] - frames)).astype(np.float32)


def sealed_lips_pose(template) -> np.ndarray:
    """(V, 4) float32 for a template asset: the corpus rules' /p b m/ pose (lips sealed and
    pressed, animation.visemes) as positions, and the smooth lip weight."""
    from ..animation.visemes import VISEMES

    names = list(template.morph_names)
    weights = np.zeros((1, len(names)), np.float32)
    for name, value in VISEMES[VISEME].pose.items():
        weights[0, names.index(name)] = value
    sealed = template.vertices(weights)[0]
    share = np.linalg.norm(template.morph_deltas[names.index(WEIGHT_MORPH)], axis=1)
    share = share / max(float(share.max()), 1e-12)
    t = np.clip((share - WEIGHT_FROM) / (WEIGHT_TO - WEIGHT_FROM), 0.0, 1.0)
    w = t * t * (3 - 2 * t)  # smoothstep: no kink where the weight starts or saturates
    return np.concatenate([sealed, w[:, None]], axis=1).astype(np.float32)


def write_pose(path: Path, pose: np.ndarray) -> None:
    path.write_bytes(np.ascontiguousarray(pose, "<f4").tobytes())


VISEME_HEAD = f"softmax of the model's viseme head, class {VISEME} (p b m)"


def manifest_block(r: ClosureRange, vertex_count: int, detector: str = VISEME_HEAD) -> dict:
    """The manifest's `closure` block; `detector` says in words what closure.onnx computes."""
    return {"graph": GRAPH, "pose": {"file": POSE_FILE, "dtype": "float32", "shape": [vertex_count, 4]},
            "from": r.lo, "to": r.hi, "viseme": VISEME,
            "method": f"detector: {detector}; pose: the corpus rules' {VISEME} pose on the template; weight: smoothstep "
                      f"of the vertex's share of {WEIGHT_MORPH}'s largest displacement from {WEIGHT_FROM} to {WEIGHT_TO}"}
