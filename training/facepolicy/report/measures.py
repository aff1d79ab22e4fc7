"""What the report measures on one predicted sequence beyond the Table I metrics
(evaluate/metrics.py): mouth opening per viseme class and how well its track follows the ground
truth's, and the vertices the figures follow."""
from __future__ import annotations

import numpy as np

from ..animation.visemes import VISEME_CLASSES
from ..evaluate.metrics import MeasureUnavailable, mouth_opening, sequence_metrics, track_correlation

# Per-sequence values that the table reports; FDD enters as |FDD| (evaluate.metrics.aggregate does the same).
METRICS = ("mve", "lve", "fdd", "ufve", "lip_jerk", "mouth_r")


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
