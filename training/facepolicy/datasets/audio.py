"""Reading a dataset's audio files: mono, at the model's sample rate, errors naming the file."""
from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import soundfile as sf
from scipy.signal import resample_poly

from .base import DatasetError


def read_mono(path: str | Path, sample_rate: int) -> np.ndarray:
    """float32 (S,) at `sample_rate`: channels averaged, resampled with a polyphase filter."""
    try:
        audio, sr = sf.read(path, dtype="float32", always_2d=True)
    except Exception as exc:
        raise DatasetError(f"{path}: unreadable audio ({exc})") from exc
    audio = audio.mean(axis=1)
    if sr != sample_rate:
        r = Fraction(sample_rate, sr)
        audio = resample_poly(audio, r.numerator, r.denominator)
    return audio.astype(np.float32)
