"""Reference points for the evaluation: the static template, and a loudness -> jawOpen heuristic
(the classic "open the mouth when it is loud" lip flap), fitted on the training split."""
from __future__ import annotations

import numpy as np


def frame_loudness_db(audio: np.ndarray, n_frames: int, sample_rate: int, fps: float) -> np.ndarray:
    """RMS level (dB) in a 66 ms window centred on each frame's time n / fps."""
    spf = sample_rate / fps
    half = int(round(spf))
    out = np.empty(n_frames, np.float64)
    for n in range(n_frames):
        c = int(round(n * spf))
        seg = audio[max(0, c - half):c + half]
        out[n] = 20 * np.log10(np.sqrt(np.mean(seg.astype(np.float64) ** 2)) + 1e-5) if len(seg) else -100.0
    return out


class JawHeuristic:
    """jawOpen weight = gain * clip((dB - max_dB + range) / range, 0, 1), per sequence."""

    def __init__(self, template: np.ndarray, jaw_delta: np.ndarray, sample_rate: int, fps: float):
        self.template, self.jaw = template.astype(np.float32), jaw_delta.astype(np.float32)
        self.sample_rate, self.fps = sample_rate, fps
        self.gain, self.range_db = 0.3, 30.0

    def weights(self, audio: np.ndarray, n_frames: int, gain: float | None = None, range_db: float | None = None):
        gain = self.gain if gain is None else gain
        range_db = self.range_db if range_db is None else range_db
        db = frame_loudness_db(audio, n_frames, self.sample_rate, self.fps)
        return gain * np.clip((db - db.max() + range_db) / range_db, 0.0, 1.0)

    def predict(self, audio: np.ndarray, n_frames: int) -> np.ndarray:
        w = self.weights(audio, n_frames)
        return (self.template[None] + w[:, None, None].astype(np.float32) * self.jaw[None]).astype(np.float32)

    @classmethod
    def for_head(cls, template: np.ndarray, asset, sample_rate: int, fps: float) -> "JawHeuristic":
        """On `template` (V, 3), moved by the template asset's jawOpen target."""
        return cls(template, asset.morph_deltas[asset.morph_names.index("jawOpen")], sample_rate, fps)

    def fit_on_split(self, ds, count: int, seed: int) -> list[str]:
        """Fit on `count` training sequences of `ds` drawn with `seed` (eval and the report draw
        them alike); returns their ids."""
        train = ds.ids("train")
        ids = [train[i] for i in np.random.default_rng(seed).permutation(len(train))[:count]]
        self.fit([ds[i] for i in ids], ds.lip)
        return ids

    def fit(self, sequences, lip: np.ndarray) -> "JawHeuristic":
        """Grid search of gain and range minimising the lip-vertex squared error."""
        best = (np.inf, self.gain, self.range_db)
        data = [(s.audio, s.vertices[:, lip]) for s in sequences]
        jaw_lip, tmpl_lip = self.jaw[lip], self.template[lip]
        for range_db in (15.0, 20.0, 30.0, 40.0, 50.0):
            feats = [self.weights(a, len(v), 1.0, range_db) for a, v in data]
            for gain in np.linspace(0.05, 1.0, 20):
                err = 0.0
                for w, (_, v) in zip(feats, data):
                    pred = tmpl_lip[None] + gain * w[:, None, None] * jaw_lip[None]
                    err += float(np.sum((pred - v) ** 2))
                if err < best[0]:
                    best = (err, float(gain), range_db)
        _, self.gain, self.range_db = best
        return self
