"""Reading any common audio file as mono float32 at the model's rate, with clear errors.

Everything a header claims is checked before a sample is decoded or resampled: the sample rate
(MIN_RATE..MAX_RATE), the channel count (at most MAX_CHANNELS), the length (MIN_SECONDS..MAX_SECONDS);
then every decoded sample must be finite and within ±MAX_SAMPLE_PEAK. Each error names the file, the defect and what to do."""
from __future__ import annotations

import shutil
import subprocess
from fractions import Fraction
from pathlib import Path

import numpy as np

MIN_SECONDS = 0.1
MAX_SECONDS = 600.0
MIN_RATE = 4000  # below any speech recording
MAX_RATE = 384000  # above any audio interface
MAX_CHANNELS = 32  # the most Web Audio mixes down: the browser half takes the same files
# Float samples are nominally within ±1; a little over is normal (inter-sample peaks, loud
# mastering), far over is a float file written without normalising: it would animate garbage.
# The browser refuses the same (src/audio/decode.ts, MAX_SAMPLE_PEAK).
MAX_SAMPLE_PEAK = 4.0
_BLOCK = 1 << 16


class AudioError(ValueError):
    """An input file is not usable audio; the message names the file and what to do."""


def _decode_ffmpeg(path: Path, sample_rate: int) -> np.ndarray:
    if shutil.which("ffmpeg") is None:
        raise AudioError(f"{path}: format not readable by libsndfile and ffmpeg is not installed; convert it to WAV or FLAC")
    # -t: a file longer than the limit decodes only to just past it, so the length check below
    # sees it without the whole file in memory.
    proc = subprocess.run(["ffmpeg", "-nostdin", "-v", "error", "-i", str(path), "-t", f"{MAX_SECONDS + 1:g}",
                           "-f", "f32le", "-ac", "1", "-ar", str(sample_rate), "-"], capture_output=True)
    if proc.returncode != 0:
        detail = proc.stderr.decode(errors="replace").strip().splitlines()
        raise AudioError(f"{path}: not a readable audio file ({(detail[-1] if detail else 'ffmpeg failed')[:200]}); "
                         "convert it to WAV, FLAC or OGG")
    return np.frombuffer(proc.stdout, dtype="<f4").astype(np.float32)


def resample(audio: np.ndarray, rate_in: int, rate_out: int) -> np.ndarray:
    if rate_in == rate_out:
        return audio.astype(np.float32)
    from scipy.signal import resample_poly

    r = Fraction(rate_out, rate_in).limit_denominator(1000)
    return resample_poly(audio, r.numerator, r.denominator).astype(np.float32)


def check_header(name: str, rate, channels: int, frames: int) -> None:
    """What a file's header claims, before anything is decoded: rate, channels, length."""
    if not (isinstance(rate, (int, np.integer)) and MIN_RATE <= rate <= MAX_RATE):
        raise AudioError(f"{name}: the header claims a sample rate of {rate:g} Hz, not a real audio rate "
                         f"({MIN_RATE} to {MAX_RATE} Hz); the header is damaged: re-encode the file "
                         "(e.g. ffmpeg -i in -ar 16000 out.wav)")
    if channels < 1 or channels > MAX_CHANNELS:
        raise AudioError(f"{name}: {channels} channels, at most {MAX_CHANNELS} are read; mix it down to mono "
                         "(e.g. ffmpeg -i in -ac 1 out.wav)")
    if frames <= 0:
        raise AudioError(f"{name}: no audio samples in the file; record or export it again")
    check_length(frames / rate, name)


def check_length(seconds: float, name: str) -> None:
    if seconds < MIN_SECONDS:
        raise AudioError(f"{name}: {seconds:.3f} s of audio; at least {MIN_SECONDS} s is needed")
    if seconds > MAX_SECONDS:
        raise AudioError(f"{name}: {seconds:.0f} s of audio; at most {MAX_SECONDS:.0f} s per call: split the file "
                         f"(e.g. ffmpeg -i in -f segment -segment_time {MAX_SECONDS:.0f} part%03d.wav)")


def _read_soundfile(f, name: str) -> tuple[np.ndarray, int]:
    """Mono float32 and its rate from an open soundfile.SoundFile, the header checked before any
    sample is read, mixed down block by block (a 32-channel file never sits in memory whole)."""
    check_header(name, f.samplerate, f.channels, f.frames)
    limit = int(MAX_SECONDS * f.samplerate) + _BLOCK
    parts, total = [], 0
    for block in f.blocks(blocksize=_BLOCK, dtype="float32", always_2d=True):
        _check_samples(block, name)
        mono = block.mean(axis=1, dtype=np.float32) if block.shape[1] > 1 else block[:, 0].copy()
        parts.append(mono)
        total += len(mono)
        if total > limit:
            break
    return (np.concatenate(parts) if parts else np.zeros(0, np.float32)), f.samplerate


def _check_samples(audio: np.ndarray, name: str) -> None:
    """NaN, infinite or far over full scale (any channel, before the mixdown) is refused."""
    if not np.all(np.isfinite(audio)):
        raise AudioError(f"{name}: contains NaN or infinite samples: the file is damaged; re-encode it as "
                         "16-bit PCM from the original recording")
    peak = float(np.abs(audio).max()) if audio.size else 0.0
    if peak > MAX_SAMPLE_PEAK:
        raise AudioError(f"{name}: samples far beyond full scale (±1): they reach {peak:.4g}, more than "
                         f"{MAX_SAMPLE_PEAK:g}; a float file written without normalising would animate garbage: "
                         "normalise it (e.g. sox --norm in.wav out.wav)")


def read_audio(path: str | Path, sample_rate: int) -> np.ndarray:
    """Mono float32 at `sample_rate`; any channel count up to 32 and any real rate; 0.1 s to 10 min.
    The length is checked from the header before decoding and again before resampling."""
    import soundfile as sf

    path = Path(path)
    if not path.is_file():
        raise AudioError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise AudioError(f"{path}: empty file (0 bytes); record or export it again")
    name = str(path)
    try:
        f = sf.SoundFile(name)
    except (sf.LibsndfileError, RuntimeError, TypeError, ValueError):
        f = None  # not a format libsndfile reads
    if f is None:
        audio = _decode_ffmpeg(path, sample_rate)
    else:
        try:
            with f:
                data, rate = _read_soundfile(f, name)
        except (sf.LibsndfileError, RuntimeError) as exc:
            raise AudioError(f"{path}: cannot be decoded ({exc}); the file is damaged: convert it again") from exc
        check_length(len(data) / rate, name)  # before resampling: the header may have lied
        audio = resample(data, rate, sample_rate)
    check_length(len(audio) / sample_rate, name)
    _check_samples(audio, name)
    # Clipped or over-range input plays as full scale; the model was trained on [-1, 1].
    return np.clip(audio, -1.0, 1.0).astype(np.float32)
