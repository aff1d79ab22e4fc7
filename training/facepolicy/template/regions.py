"""Lip and upper-face vertex masks, derived from the head's own ARKit targets so that a swapped
head gets masks by the same rule, and a picture of them."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .arkit import ARKIT_INDEX

LIP_RULE = "mouthPucker"
LIP_FRACTION = 0.5
# Targets that move the lower face; the upper face is what none of them moves.
# (Smiles and cheek puffs are left out: they also lift the lower eyelids, which belong to the
# upper face.)
LOWER_FACE_TARGETS = ("jawOpen", "jawForward", "jawLeft", "jawRight", "mouthClose", "mouthFunnel",
                      "mouthPucker", "mouthLeft", "mouthRight", "mouthStretch_L", "mouthStretch_R")
STILL_M = 0.5e-3

METHOD = (
    f"lip: vertices that {LIP_RULE} (which purses the lips alone) moves by at least "
    f"{LIP_FRACTION:.0%} of its largest displacement. upper_face: vertices on the front half of "
    f"the head at or above the lowest vertex eyeBlink_L/eyeBlink_R move, that none of the "
    f"lower-face targets ({', '.join(LOWER_FACE_TARGETS)}) moves by more than {STILL_M * 1e3:g} mm.")


def region_masks(neutral: np.ndarray, deltas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lip, upper_face) vertex indices, int64, sorted."""
    mag = np.linalg.norm(deltas, axis=2)  # (52, V)
    pucker = mag[ARKIT_INDEX[LIP_RULE]]
    if pucker.max() <= 0:
        raise ValueError(f"the head's {LIP_RULE} target is empty, so lip vertices cannot be derived")
    lip = np.flatnonzero(pucker >= LIP_FRACTION * pucker.max())

    blink = mag[ARKIT_INDEX["eyeBlink_L"]] + mag[ARKIT_INDEX["eyeBlink_R"]]
    if blink.max() <= 0:
        raise ValueError("the head's eyeBlink targets are empty, so the upper face cannot be derived")
    eye_floor = neutral[blink > 0.05 * blink.max(), 1].min()
    centre_z = 0.5 * (neutral[:, 2].min() + neutral[:, 2].max())
    lower = mag[[ARKIT_INDEX[k] for k in LOWER_FACE_TARGETS]].max(0)
    upper = np.flatnonzero((neutral[:, 1] >= eye_floor) & (neutral[:, 2] > centre_z) & (lower <= STILL_M))
    return lip.astype(np.int64), upper.astype(np.int64)


def draw_regions(neutral: np.ndarray, faces: np.ndarray, lip: np.ndarray, upper: np.ndarray, path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    colour = np.full(len(neutral), 0)
    colour[upper] = 1
    colour[lip] = 2
    palette = np.array([[0.85, 0.85, 0.85], [0.2, 0.45, 0.9], [0.9, 0.2, 0.2]])
    fig, axes = plt.subplots(1, 2, figsize=(10, 5.6))
    for ax, (u, v, depth, title) in zip(axes, [(0, 1, 2, "front"), (2, 1, 0, "side (left: -X)")]):
        sign = 1 if depth == 2 else -1
        tri = faces[np.argsort(sign * neutral[faces, depth].mean(1))]  # painter's order, far first
        face_col = palette[np.min(colour[tri], axis=1)]  # coloured when all three corners are in
        ax.add_collection(PolyCollection(neutral[tri][:, :, [u, v]], facecolors=face_col, edgecolors=(0, 0, 0, 0.15), linewidths=0.2))
        ax.set_xlim(neutral[:, u].min(), neutral[:, u].max())
        ax.set_ylim(neutral[:, v].min(), neutral[:, v].max())
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.axis("off")
    fig.suptitle(f"lip ({len(lip)} vertices, red) and upper face ({len(upper)} vertices, blue)")
    tmp = Path(str(path) + ".tmp.png")
    fig.savefig(tmp, dpi=90, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)
