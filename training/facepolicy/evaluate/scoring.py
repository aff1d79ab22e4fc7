"""How the real-voice checks score a clip: the model, and beside it the fitted loudness heuristic
and the static template, all measured on the midline lip gap (mm above the neutral face's gap)
and on the lips' rest after the clip (lip_gap.py holds the measures)."""
from __future__ import annotations

import numpy as np

from .baselines import JawHeuristic
from .conditions import HEURISTIC_GAIN, HEURISTIC_RANGE_DB
from .lip_gap import rest_measures
from .metrics import mouth_opening, mouth_vertices


class Scorer:
    def __init__(self, asset, sample_rate: int, fps: float, baselines: bool):
        self.asset, self.fps = asset, fps
        self.template = asset.neutral.astype(np.float64)
        self.pair = mouth_vertices(asset)
        self.neutral_gap = float(self.template[self.pair[0], 1] - self.template[self.pair[1], 1])
        self.heuristic = JawHeuristic.for_head(asset.neutral, asset, sample_rate, fps)
        self.heuristic.gain, self.heuristic.range_db = HEURISTIC_GAIN, HEURISTIC_RANGE_DB
        self.methods = ["model"] + (["heuristic", "static"] if baselines else [])

    def gap(self, vertices) -> np.ndarray:
        return (mouth_opening(np.asarray(vertices, np.float64), self.pair) - self.neutral_gap) * 1e3

    def predictions(self, model_frames: np.ndarray, audio: np.ndarray) -> dict[str, np.ndarray]:
        """Every method's frames for one clip, the model's given."""
        preds = {"model": model_frames}
        if "heuristic" in self.methods:
            preds["heuristic"] = self.heuristic.predict(audio, len(model_frames))
            preds["static"] = np.repeat(self.asset.neutral[None], len(model_frames), 0)
        return preds

    def add(self, acc: dict, preds: dict, ref_gap: np.ndarray, phones, start: int, measure) -> None:
        """Appends each method's measures of one clip to acc[method] = (per clip, rest, rest gap):
        `measure(gap, ref_gap, phones, fps)` for the speech, rest from frame `start` on."""
        for m, frames in preds.items():
            gap = self.gap(frames)
            per, rest, rest_gap = acc[m]
            per.append(measure(gap, ref_gap, phones, self.fps))
            rest.append(rest_measures(frames, self.template, self.asset.lip, start))
            rest_gap.append(gap[start:])
