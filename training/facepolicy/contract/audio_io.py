"""Reading any common audio file as mono float32 at the model's rate, with clear errors."""
from __future__ import annotations

import shutil
import subprocess
from fractions import Fraction
from pathlib import Path

import numpy as np

MIN_SECONDS = 0.1
MAX_SECONDS = 600.0


class AudioError(ValueError):
    """An input file is not usable audio; the message names the file and what to do."""


def _decode_ffmpeg(path: Path, sample_rate: int) -> np.ndarray:
    if shutil.which("ffmpeg") is None:
        raise AudioError(f"{path}: format not readable by libsndfile and ffmpeg is not installed; convert it to WAV or FLAC")
    proc = subprocess.run(["ffmpeg", "-nostdin", "-v", "error", "-i", str(path), "-f", "f32le", "-ac", "1",
                           "-ar", str(sample_rate), "-"], capture_output=True)
    if proc.returncode != 0:
        raise AudioError(f"{path}: not a readable audio file ({proc.stderr.decode(errors='replace').strip()[:200]})")
    return np.frombuffer(proc.stdout, dtype="<f4").astype(np.float32)


def resample(audio: np.ndarray, rate_in: int, rate_out: int) -> np.ndarray:
    if rate_in == rate_out:
        return audio.astype(np.float32)
    from scipy.signal import resample_poly

    r = Fraction(rate_out, rate_in).limit_denominator(1000)
    return resample_poly(audio, r.numerator, r.denominator).astype(np.float32)


def to_mono(audio: np.ndarray) -> np.ndarray:
    return audio.mean(axis=1) if audio.ndim == 2 else audio


def read_audio(path: str | Path, sample_rate: int) -> np.ndarray:
    """Mono float32 at `sample_rate`; any channel count and rate; 0.1 s to 10 min."""
    import soundfile as sf

    path = Path(path)
    if not path.is_file():
        raise AudioError(f"{path}: no such file")
    try:
        data, rate = sf.read(str(path), dtype="float32", always_2d=True)
        audio = resample(to_mono(data), rate, sample_rate)
    except (sf.LibsndfileError, RuntimeError, TypeError):
        audio = _decode_ffmpeg(path, sample_rate)
    return check_audio(audio, sample_rate, str(path))


def check_audio(audio: np.ndarray, sample_rate: int, name: str = "audio") -> np.ndarray:
    seconds = len(audio) / sample_rate
    if seconds < MIN_SECONDS:
        raise AudioError(f"{name}: {seconds:.3f} s of audio; at least {MIN_SECONDS} s is needed")
    if seconds > MAX_SECONDS:
        raise AudioError(f"{name}: {seconds:.0f} s of audio; at most {MAX_SECONDS:.0f} s per call: split the file")
    if not np.all(np.isfinite(audio)):
        raise AudioError(f"{name}: contains NaN or infinite samples")
    # Clipped or over-range input plays as full scale; the model was trained on [-1, 1].
    return np.clip(audio, -1.0, 1.0).astype(np.float32)
