"""Articulation gain (docs/model-contract.md §6b): the loop emits its frames with the mouth's large
motions scaled up. A one-step DDIM sample lies near the mean of what the audio allows, and a mean
opens less than any one utterance does; the gain restores the amplitude of motions beyond a dead
zone and leaves small ones (a face at rest, lips pressed shut) where the loop put them. The
history keeps the loop's own frames: the policy observes what it was trained to observe.

The weights file holds one float32 per vertex: 1 on the lips and jaw, 0 away from the mouth,
smooth in between, so the scaling never tears the mesh at a region's edge."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

WEIGHTS_FILE = "articulation.bin"
MAX_GAIN = 4.0
DEFAULT_DEAD_ZONE = 0.001  # metres: a face at rest moves its lips by less (docs/results.md)
# A vertex's weight rises from 0 to 1 as its share of the largest displacement of either morph
# goes from WEIGHT_FROM to WEIGHT_TO: mouthPucker moves the lips alone, jawOpen the jaw and lower lip.
WEIGHT_MORPHS, WEIGHT_FROM, WEIGHT_TO = ("mouthPucker", "jawOpen"), 0.15, 0.45


@dataclass(frozen=True)
class Articulation:
    """Gain G on displacements from the template beyond dead_zone metres."""
    gain: float
    dead_zone: float

    def __post_init__(self):
        if not (np.isfinite(self.gain) and 0.0 < self.gain <= MAX_GAIN):
            raise ValueError(f"articulation gain must be a finite number in (0, {MAX_GAIN:g}], got {self.gain}")
        if not (np.isfinite(self.dead_zone) and self.dead_zone >= 0.0):
            raise ValueError(f"articulation dead zone must be a finite number >= 0 (metres), got {self.dead_zone}")


def articulate_frames(frames: np.ndarray, template: np.ndarray, weights: np.ndarray, gain: float,
                      dead_zone: float) -> np.ndarray:
    """frames (N, V, 3) float32 -> the emitted frames: each vertex's displacement d from the template
    scaled by 1 + (G - 1) w_v (1 - d0 / |d|) where |d| > d0. In float64 throughout, each coordinate
    rounded to float32 once, in the order the contract spells out (the browser's bits are these)."""
    x = np.asarray(frames, np.float32).astype(np.float64)
    d = x - np.asarray(template, np.float32).astype(np.float64)[None]
    n = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2])
    beyond = n > dead_zone
    scale = (float(gain) - 1.0) * np.asarray(weights, np.float32).astype(np.float64)[None]
    k = np.where(beyond, scale * (1.0 - dead_zone / np.where(beyond, n, 1.0)), 0.0)[..., None]
    # Where k = 0 the frame is kept as it is: x + 0 d could turn a coordinate of -0.0 into +0.0.
    return np.where(k != 0, x + k * d, x).astype(np.float32)


def mouth_weights(template) -> np.ndarray:
    """(V,) float32 for a template asset: the smoothstep of each vertex's share of the largest
    displacement of mouthPucker or jawOpen (whichever is larger for that vertex)."""
    names = list(template.morph_names)
    share = np.zeros(len(template.neutral))
    for morph in WEIGHT_MORPHS:
        d = np.linalg.norm(template.morph_deltas[names.index(morph)], axis=1)
        share = np.maximum(share, d / max(float(d.max()), 1e-12))
    t = np.clip((share - WEIGHT_FROM) / (WEIGHT_TO - WEIGHT_FROM), 0.0, 1.0)
    return (t * t * (3 - 2 * t)).astype(np.float32)  # smoothstep: no kink where the weight starts or saturates


def write_weights(path: Path, weights: np.ndarray) -> None:
    path.write_bytes(np.ascontiguousarray(weights, "<f4").tobytes())


def manifest_block(a: Articulation, vertex_count: int, chosen: str) -> dict:
    """The manifest's `articulation` block; `chosen` says in words how G and d0 were picked."""
    return {"gain": a.gain, "dead_zone": a.dead_zone,
            "weights": {"file": WEIGHTS_FILE, "dtype": "float32", "shape": [vertex_count]},
            "method": f"{chosen}; weights: smoothstep of the vertex's share of the largest displacement of "
                      f"{' or '.join(WEIGHT_MORPHS)} from {WEIGHT_FROM} to {WEIGHT_TO}"}
