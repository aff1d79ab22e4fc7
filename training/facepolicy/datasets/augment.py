"""On-the-fly augmentation that makes clean synthetic speech sound like real microphones.

Every transform keeps audio and face in step: only `speed` changes timing, and it resamples the
face track, the phone times and the viseme ids by the same factor."""
from __future__ import annotations

from dataclasses import dataclass, replace
from fractions import Fraction

import numpy as np
from scipy import signal

from .base import Sequence


@dataclass(frozen=True)
class AugmentConfig:
    sample_rate: int = 16000
    fps: float = 30.0
    p_speed: float = 0.5
    speed_range: tuple[float, float] = (0.9, 1.1)
    p_reverb: float = 0.4
    rt60_range: tuple[float, float] = (0.15, 0.7)  # seconds: small room to living room
    p_bandlimit: float = 0.4
    p_noise: float = 0.6
    snr_db_range: tuple[float, float] = (8.0, 40.0)
    p_gain: float = 0.8
    gain_db_range: tuple[float, float] = (-18.0, 6.0)


def change_speed(seq: Sequence, factor: float, sample_rate: int, fps: float) -> Sequence:
    """Play `factor` times faster (pitch moves too, like tape speed) and retime the face to match."""
    if factor <= 0:
        raise ValueError(f"speed factor must be positive, got {factor}")
    ratio = Fraction(1 / factor).limit_denominator(100)
    audio = signal.resample_poly(seq.audio, ratio.numerator, ratio.denominator).astype(np.float32)
    t_old = seq.vertices.shape[0]
    t_new = max(1, int(round(t_old / factor)))
    # Frame j of the new track shows what frame j*factor of the old one showed.
    src = np.clip(np.arange(t_new) * factor, 0, t_old - 1)
    lo = np.floor(src).astype(np.int64)
    hi = np.minimum(lo + 1, t_old - 1)
    frac = (src - lo).astype(np.float32)[:, None, None]
    vertices = (seq.vertices[lo] * (1 - frac) + seq.vertices[hi] * frac).astype(np.float32)
    phones = None if seq.phones is None else [(s / factor, e / factor, p) for s, e, p in seq.phones]
    visemes = None if seq.viseme_ids is None else seq.viseme_ids[np.rint(src).astype(np.int64)]
    return replace(seq, audio=audio, vertices=vertices, phones=phones, viseme_ids=visemes)


def add_reverb(audio: np.ndarray, rng: np.random.Generator, rt60: float, sample_rate: int) -> np.ndarray:
    """Convolve with a synthetic room response: exponentially decaying noise (the standard
    statistical model of late reverberation) after a direct-path impulse."""
    n = int(rt60 * sample_rate)
    t = np.arange(n) / sample_rate
    ir = rng.standard_normal(n) * np.exp(-6.9078 * t / rt60)  # -60 dB at rt60
    ir[0] = 0.0
    ir *= rng.uniform(0.2, 0.6) / (np.sqrt(np.sum(ir**2)) + 1e-12)
    ir[0] = 1.0
    wet = signal.fftconvolve(audio, ir)[: len(audio)]
    peak_in, peak_out = np.max(np.abs(audio)) + 1e-9, np.max(np.abs(wet)) + 1e-9
    return (wet * (peak_in / peak_out)).astype(np.float32)


def band_limit(audio: np.ndarray, rng: np.random.Generator, sample_rate: int) -> np.ndarray:
    """A cheap microphone or phone line: high-pass 60-300 Hz, low-pass 3-7.5 kHz."""
    low = rng.uniform(60, 300)
    high = min(rng.uniform(3000, 7500), 0.45 * sample_rate)
    sos = signal.butter(4, [low, high], btype="bandpass", fs=sample_rate, output="sos")
    return signal.sosfilt(sos, audio).astype(np.float32)


def add_noise(audio: np.ndarray, rng: np.random.Generator, snr_db: float) -> np.ndarray:
    """White, pink or brown noise at a given signal-to-noise ratio (speech power over active frames)."""
    n = len(audio)
    white = rng.standard_normal(n)
    colour = rng.integers(3)
    if colour == 1:  # pink: 1/f power, shaped in the frequency domain
        spec = np.fft.rfft(white)
        spec /= np.sqrt(np.maximum(np.arange(len(spec)), 1))
        noise = np.fft.irfft(spec, n)
    elif colour == 2:  # brown-ish: a leaky integrator, so it cannot drift off to a DC offset
        noise = signal.lfilter([1.0], [1.0, -0.995], white)
    else:
        noise = white
    speech_power = np.mean(audio[np.abs(audio) > 0.02 * np.max(np.abs(audio)) + 1e-9] ** 2) if n else 0.0
    noise_power = np.mean(noise**2) + 1e-12
    noise *= np.sqrt(speech_power / noise_power / 10 ** (snr_db / 10))
    return (audio + noise).astype(np.float32)


def pad_with_silence(seq: Sequence, rng: np.random.Generator, rest: np.ndarray,
                     seconds_range: tuple[float, float] = (0.2, 1.5), settle_s: float = 0.2,
                     sample_rate: int = 16000, fps: float = 30.0) -> Sequence:
    """Silence before the speech, after it, or both, with the face at `rest` there, easing to the
    sequence's first frame (and from its last) over `settle_s`.

    The generated corpus cuts its clips within a few milliseconds of the speech and its faces start
    and end mid-word, so without this a model never sees a long silence and, in silence or in a quiet
    room's noise, does not learn to bring the lips back to rest. Noise added afterwards by `augment`
    lands on the silence too: noise alone, face at rest."""
    if seq.audio.size == 0 or seq.vertices.shape[0] == 0:
        raise ValueError(f"sequence {seq.id}: empty audio or face cannot be padded")
    if rest.shape != seq.vertices.shape[1:]:
        raise ValueError(f"sequence {seq.id}: rest pose {rest.shape} does not match its vertices {seq.vertices.shape[1:]}")
    side = int(rng.integers(3))  # 0: before, 1: after, 2: both
    frames = [int(round(rng.uniform(*seconds_range) * fps)) if pick else 0 for pick in (side != 1, side != 0)]
    samples = [int(round(n * sample_rate / fps)) for n in frames]

    def eased(n: int, edge: np.ndarray, towards_speech: bool) -> np.ndarray:
        # Seconds between each padded frame and the speech; a raised cosine from the edge frame to rest.
        gap = (np.arange(n, 0, -1) if towards_speech else np.arange(1, n + 1)) / fps
        w = 0.5 * (1 + np.cos(np.pi * np.minimum(gap / settle_s, 1.0)))
        return (rest + w[:, None, None] * (edge - rest)).astype(np.float32)

    vertices = np.concatenate([eased(frames[0], seq.vertices[0], True), seq.vertices,
                               eased(frames[1], seq.vertices[-1], False)])
    audio = np.concatenate([np.zeros(samples[0], np.float32), seq.audio.astype(np.float32),
                            np.zeros(samples[1], np.float32)])
    visemes = None if seq.viseme_ids is None else np.concatenate(
        [np.zeros(frames[0], seq.viseme_ids.dtype), seq.viseme_ids, np.zeros(frames[1], seq.viseme_ids.dtype)])
    phones = None
    if seq.phones is not None:
        lead, end = samples[0] / sample_rate, len(audio) / sample_rate
        phones = [(s + lead, e + lead, p) for s, e, p in seq.phones]
        phones = ([(0.0, lead, "")] if samples[0] else []) + phones + ([(end - samples[1] / sample_rate, end, "")] if samples[1] else [])
    return replace(seq, audio=audio, vertices=vertices, phones=phones, viseme_ids=visemes)


def augment(seq: Sequence, rng: np.random.Generator, config: AugmentConfig = AugmentConfig()) -> Sequence:
    """Random microphone/room conditions, drawn from `rng` (deterministic for a seeded generator)."""
    if seq.audio.size == 0:
        raise ValueError(f"sequence {seq.id}: empty audio cannot be augmented")
    if rng.random() < config.p_speed:
        seq = change_speed(seq, rng.uniform(*config.speed_range), config.sample_rate, config.fps)
    audio = seq.audio.astype(np.float32)
    if rng.random() < config.p_reverb:
        audio = add_reverb(audio, rng, rng.uniform(*config.rt60_range), config.sample_rate)
    if rng.random() < config.p_bandlimit:
        audio = band_limit(audio, rng, config.sample_rate)
    if rng.random() < config.p_noise:
        audio = add_noise(audio, rng, rng.uniform(*config.snr_db_range))
    if rng.random() < config.p_gain:
        audio = audio * np.float32(10 ** (rng.uniform(*config.gain_db_range) / 20))
    # Real recordings clip rather than exceed full scale.
    audio = np.clip(audio, -1.0, 1.0).astype(np.float32)
    if not np.all(np.isfinite(audio)):
        raise FloatingPointError(f"sequence {seq.id}: augmentation produced non-finite audio")
    return replace(seq, audio=audio)
