"""Quality metrics on vertex sequences (T, V, 3) in metres, with the template's region masks: MVE,
LVE, UFVE, FDD and lip jerk (defined in docs/results.md, "Metric definitions"), and the mouth
opening (the inner-lip gap on the midline) with the Pearson r of its track against another's."""
from __future__ import annotations

import numpy as np


def _check(pred: np.ndarray, gt: np.ndarray) -> None:
    if pred.shape != gt.shape or pred.ndim != 3 or pred.shape[2] != 3:
        raise ValueError(f"prediction {pred.shape} and ground truth {gt.shape} must both be (T, V, 3)")
    if not (np.all(np.isfinite(pred)) and np.all(np.isfinite(gt))):
        raise ValueError("vertex sequences contain NaN or inf")


def mve(pred, gt) -> float:
    _check(pred, gt)
    return float(np.linalg.norm(pred - gt, axis=2).mean())


def lve(pred, gt, lip) -> float:
    _check(pred, gt)
    sq = np.sum((pred[:, lip] - gt[:, lip]) ** 2, axis=2)
    return float(sq.max(axis=1).mean())


def ufve(pred, gt, upper) -> float:
    _check(pred, gt)
    return float(np.linalg.norm(pred[:, upper] - gt[:, upper], axis=2).mean())


def upper_dynamics(x, template, upper) -> float:
    motion = np.sum((x[:, upper] - template[upper]) ** 2, axis=2)  # (T, |upper|)
    return float(motion.std(axis=0).mean())


def fdd(pred, gt, template, upper) -> float:
    _check(pred, gt)
    return upper_dynamics(gt, template, upper) - upper_dynamics(pred, template, upper)


def lip_jerk(x, lip, fps: float) -> float:
    if x.shape[0] < 4:
        return 0.0
    j = np.diff(x[:, lip], n=3, axis=0) * fps**3
    return float(np.linalg.norm(j, axis=2).mean())


def sequence_metrics(pred, gt, template, lip, upper, fps) -> dict[str, float]:
    return {"mve": mve(pred, gt), "lve": lve(pred, gt, lip), "ufve": ufve(pred, gt, upper),
            "fdd": fdd(pred, gt, template, upper), "lip_jerk": lip_jerk(pred, lip, fps),
            "gt_lip_jerk": lip_jerk(gt, lip, fps)}


def aggregate(per_sequence: list[dict[str, float]]) -> dict[str, float]:
    """Means over sequences; FDD as mean |FDD| plus the signed mean."""
    if not per_sequence:
        raise ValueError("no sequences to aggregate")
    out = {k: float(np.mean([m[k] for m in per_sequence])) for k in per_sequence[0] if k != "fdd"}
    out["fdd"] = float(np.mean([abs(m["fdd"]) for m in per_sequence]))
    out["fdd_signed"] = float(np.mean([m["fdd"] for m in per_sequence]))
    out["sequences"] = len(per_sequence)
    return out


class MeasureUnavailable(ValueError):
    """The dataset lacks what a measure needs (the message says what)."""


def mouth_vertices(template_asset) -> tuple[int, int]:
    """(upper, lower): the inner edges of the upper and lower lip on the midline. The lower lip is
    what jawOpen moves; the upper lip is the rest of the midline lip vertices."""
    if template_asset is None or "jawOpen" not in getattr(template_asset, "morph_names", []):
        raise MeasureUnavailable("mouth opening needs the template's jawOpen target to tell the lower lip from "
                                 "the upper (a facepolicy corpus has it; VOCASET/BIWI folders do not)")
    t = template_asset
    mid = t.lip[np.abs(t.neutral[t.lip, 0] - np.median(t.neutral[t.lip, 0])) < 0.003]
    jaw = np.linalg.norm(t.morph_deltas[t.morph_names.index("jawOpen")][mid], axis=1)
    upper, lower = mid[jaw < 0.3 * jaw.max()], mid[jaw >= 0.3 * jaw.max()]
    if len(upper) == 0 or len(lower) == 0:
        raise MeasureUnavailable("no midline lip vertices on one side of the mouth: the lip mask does not span the lips")
    return int(upper[np.argmin(t.neutral[upper, 1])]), int(lower[np.argmax(t.neutral[lower, 1])])


def mouth_opening(vertices: np.ndarray, pair: tuple[int, int]) -> np.ndarray:
    """(T, V, 3) -> (T,) vertical inner-lip gap in metres."""
    return vertices[:, pair[0], 1] - vertices[:, pair[1], 1]


def track_correlation(pred: np.ndarray, gt: np.ndarray) -> float:
    """Pearson r of two tracks; 0 when the prediction does not move (a static face follows nothing)."""
    sp, sg = float(np.std(pred)), float(np.std(gt))
    if sp < 1e-9 or sg < 1e-9:
        return 0.0
    return float(np.mean((pred - pred.mean()) * (gt - gt.mean())) / (sp * sg))
