"""Per-frame loudness, which drives how far the jaw opens."""
from __future__ import annotations

import numpy as np


def loudness(audio: np.ndarray, sample_rate: int, fps: float, n_frames: int, range_db: float = 30.0) -> np.ndarray:
    """(T,) in [0, 1]: frame RMS in dB, 0 at `range_db` below the utterance's loud level (95th
    percentile), 1 at it. A 40 ms window centred on each frame keeps it smooth."""
    centres = (np.arange(n_frames) + 0.5) / fps
    half = int(0.02 * sample_rate)
    x = audio.astype(np.float64)
    cs = np.concatenate([[0.0], np.cumsum(x * x)])
    idx = np.clip((centres * sample_rate).astype(np.int64), 0, len(x))
    lo, hi = np.clip(idx - half, 0, len(x)), np.clip(idx + half, 0, len(x))
    power = (cs[hi] - cs[lo]) / np.maximum(hi - lo, 1)
    db = 10 * np.log10(power + 1e-12)
    ref = np.percentile(db, 95) if n_frames else 0.0
    return np.clip((db - (ref - range_db)) / range_db, 0.0, 1.0).astype(np.float32)
