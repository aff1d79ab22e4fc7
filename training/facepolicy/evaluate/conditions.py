"""The listening conditions of the real-voice check (real_voice.py): what is under and after
each recorded word: digital silence, white or pink noise at an RMS level, or a laptop-microphone-
like chain. All noise is drawn from the generator given, so a run is reproducible."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TAIL_S = 3.0
SETTLE_S = 0.5  # rest is measured from this far into the tail
# The loudness -> jawOpen heuristic as `facepolicy eval` fitted it on data/corpus-default's
# training split (grid search of the lip error): fixed here so the checks need no corpus.
HEURISTIC_GAIN = 0.2
HEURISTIC_RANGE_DB = 30.0


class RealVoiceError(ValueError):
    """The check cannot run as asked; the message says what to change."""


@dataclass(frozen=True)
class Condition:
    """What is under and after each word: noise colour and RMS level (dBFS), or the mic chain."""
    noise: str | None = None  # 'white' | 'pink'
    level_dbfs: float = -math.inf
    laptop_mic: bool = False


CONDITIONS: dict[str, Condition] = {
    "silence": Condition(),
    "white -50 dBFS": Condition("white", -50.0),
    "pink -50 dBFS": Condition("pink", -50.0),
    "white -35 dBFS": Condition("white", -35.0),
    "pink -35 dBFS": Condition("pink", -35.0),
    "laptop mic": Condition(laptop_mic=True),
}


def white_noise(n: int, level_dbfs: float, rng: np.random.Generator) -> np.ndarray:
    return (10 ** (level_dbfs / 20) * rng.standard_normal(n)).astype(np.float32)


def pink_noise(n: int, level_dbfs: float, rng: np.random.Generator) -> np.ndarray:
    """1/f power spectrum (white noise shaped by 1/sqrt(f) in the frequency domain), at an RMS level."""
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.arange(len(spec), dtype=np.float64)
    spec[1:] /= np.sqrt(f[1:])
    spec[0] = 0.0
    x = np.fft.irfft(spec, n)
    return (x / np.sqrt(np.mean(x * x)) * 10 ** (level_dbfs / 20)).astype(np.float32)


def speech_level(audio: np.ndarray, sample_rate: int) -> float:
    """Active-speech RMS: over the 20 ms frames within 30 dB of the loudest (pauses excluded)."""
    n = int(0.02 * sample_rate)
    frames = audio[: len(audio) // n * n].astype(np.float64).reshape(-1, n)
    power = np.mean(frames ** 2, axis=1)
    if power.max() <= 0:
        raise RealVoiceError("the recording is all digital silence: no speech level to set an SNR against")
    return float(np.sqrt(np.mean(power[power >= power.max() * 1e-3])))


def laptop_mic(audio: np.ndarray, sample_rate: int, rng: np.random.Generator, snr_db: float = 25.0) -> np.ndarray:
    """A laptop microphone, roughly: captured at 48 kHz, a 100 Hz - 7 kHz band (small capsule,
    voice processing), 12 dB quieter, broadband noise at `snr_db` below the speech, resampled to
    the model's rate the way an app would (polyphase)."""
    from fractions import Fraction

    from scipy.signal import butter, resample_poly, sosfilt

    r = Fraction(48000, sample_rate)
    x = resample_poly(audio.astype(np.float64), r.numerator, r.denominator)
    x = sosfilt(butter(4, [100.0, 7000.0], btype="bandpass", fs=48000, output="sos"), x)
    x *= 10 ** (-12 / 20)
    level = speech_level(x, 48000)
    x = x + level * 10 ** (-snr_db / 20) * rng.standard_normal(len(x))
    return resample_poly(x, r.denominator, r.numerator).astype(np.float32)


def condition_audio(word: np.ndarray, sample_rate: int, cond: Condition, rng: np.random.Generator) -> np.ndarray:
    """The word, then TAIL_S of silence, with the condition's noise under all of it."""
    audio = np.concatenate([word.astype(np.float32), np.zeros(int(TAIL_S * sample_rate), np.float32)])
    if cond.laptop_mic:
        out = laptop_mic(audio, sample_rate, rng)
        return out[: len(audio)] if len(out) >= len(audio) else np.pad(out, (0, len(audio) - len(out)))
    if cond.noise == "white":
        return audio + white_noise(len(audio), cond.level_dbfs, rng)
    if cond.noise == "pink":
        return audio + pink_noise(len(audio), cond.level_dbfs, rng)
    if cond.noise is not None:
        raise RealVoiceError(f"unknown noise colour {cond.noise!r}; expected white or pink")
    return audio
