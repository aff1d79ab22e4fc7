"""What the report measures on one predicted sequence beyond evaluate/metrics.py: mouth opening
(per frame, per viseme class, and how well its track follows the ground truth's), and the
vertices the figures follow. The Table I metrics themselves come from evaluate.metrics."""
from __future__ import annotations

import numpy as np

from ..animation.visemes import VISEME_CLASSES
from ..evaluate.metrics import sequence_metrics

# Per-sequence values that the table reports; FDD enters as |FDD| (evaluate.metrics.aggregate does the same).
METRICS = ("mve", "lve", "fdd", "ufve", "lip_jerk", "mouth_r")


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


def measure_sequence(pred: np.ndarray, seq, ds, pair: tuple[int, int] | None) -> dict:
    """All per-sequence numbers of one prediction against its ground truth."""
    m = sequence_metrics(pred, seq.vertices, np.asarray(ds.template), ds.lip, ds.upper_face, ds.fps)
    out = {k: float(v) for k, v in m.items()}
    out["fdd_signed"] = out["fdd"]
    out["fdd"] = abs(out["fdd"])
    if pair is not None:
        op, og = mouth_opening(pred, pair), mouth_opening(seq.vertices, pair)
        out["mouth_r"] = track_correlation(op, og)
        out["opening_by_class"] = opening_by_class(op, seq.viseme_ids)
    return out


def opening_by_class(opening: np.ndarray, viseme_ids: np.ndarray | None) -> dict[str, list[float]]:
    """Viseme class -> [sum of opening (m), frame count], to be pooled over sequences."""
    if viseme_ids is None:
        return {}
    ids = np.asarray(viseme_ids)[: len(opening)]
    out = {}
    for k in np.unique(ids):
        sel = opening[: len(ids)][ids == k]
        out[VISEME_CLASSES[int(k)]] = [float(sel.sum()), len(sel)]
    return out


def pool_by_class(per_sequence: list[dict]) -> dict[str, float]:
    """Mean opening (m) per viseme class over all frames of all sequences."""
    sums: dict[str, list[float]] = {}
    for m in per_sequence:
        for k, (s, n) in m.get("opening_by_class", {}).items():
            acc = sums.setdefault(k, [0.0, 0])
            acc[0] += s
            acc[1] += n
    return {k: s / n for k, (s, n) in sums.items() if n}


def trajectory_vertices(gt: np.ndarray, template: np.ndarray, lip: np.ndarray,
                        mouth_pair: tuple[int, int] | None = None) -> list[dict]:
    """Three lip vertices with large ground-truth motion, each followed along the axis it moves
    most (the paper's Fig. 4 picks 'vertex trajectories with high motion amplitude in the lip
    region'): the lower and the upper lip vertically (the inner-lip pair of the mouth opening
    where known), a mouth corner sideways (spreading and rounding). Three lower-lip vertices would
    draw the same curve three times."""
    centre = template[lip].mean(axis=0)
    side = np.abs(template[lip, 0] - centre[0])
    corners = lip[side >= 0.8 * side.max()]
    if mouth_pair is not None:
        upper, lower = np.array([mouth_pair[0]]), np.array([mouth_pair[1]])
    else:
        upper, lower = lip[template[lip, 1] > centre[1]], lip[template[lip, 1] <= centre[1]]
    out = []
    for name, group, axis in (("lower lip", lower, 1), ("upper lip", upper, 1), ("mouth corner", corners, 0)):
        if len(group):
            v = int(group[np.argmax(gt[:, group, axis].std(axis=0))])
            out.append({"vertex": v, "axis": axis, "name": name})
    return out


def segments(viseme_ids: np.ndarray) -> list[tuple[int, int, int]]:
    """Runs of one class: (class, first frame, last frame + 1)."""
    out, start = [], 0
    ids = np.asarray(viseme_ids)
    for n in range(1, len(ids) + 1):
        if n == len(ids) or ids[n] != ids[start]:
            out.append((int(ids[start]), start, n))
            start = n
    return out
