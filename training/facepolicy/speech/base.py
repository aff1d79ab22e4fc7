"""What every speech engine returns, and how a missing engine is reported."""
from __future__ import annotations

import os
import pickle
import shutil
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

Phones = list[tuple[float, float, str]]  # (start_s, end_s, IPA phone); "" is silence


class EngineUnavailable(RuntimeError):
    """An engine or voice is not installed; the message names the Debian/PyPI package."""


class SynthesisError(RuntimeError):
    """The engine ran but its output was unusable (no audio, no timings, timings past the audio)."""


@dataclass(frozen=True)
class Voice:
    engine: str  # 'espeak' | 'mbrola' | 'flite' | 'festival'
    name: str  # engine-specific voice name, e.g. 'en-us+m3', 'us1', 'slt', 'kal_diphone'
    language: str  # BCP-47-ish: 'en-us', 'en-gb', 'de', ...
    person: str  # the recorded/modelled human behind it: voices of one person share a split
    params: tuple[tuple[str, float], ...] = ()  # engine settings: rate, pitch, range

    @property
    def id(self) -> str:
        return f"{self.engine}-{self.name}".replace("+", "-").replace("/", "-")

    def param(self, key: str, default: float) -> float:
        return dict(self.params).get(key, default)


@dataclass
class Speech:
    audio: np.ndarray  # float32 mono, native rate of the engine
    sample_rate: int
    phones: Phones
    voice: Voice
    text: str
    notes: dict = field(default_factory=dict)

    def check(self) -> "Speech":
        dur = len(self.audio) / self.sample_rate
        if len(self.audio) == 0 or not np.all(np.isfinite(self.audio)):
            raise SynthesisError(f"{self.voice.id}: empty or non-finite audio for {self.text!r}")
        if not self.phones:
            raise SynthesisError(f"{self.voice.id}: no phone timings for {self.text!r}")
        prev = 0.0
        for s, e, p in self.phones:
            if e < s or s < prev - 1e-6:
                raise SynthesisError(f"{self.voice.id}: phone timings out of order at {p!r} ({s:.3f}-{e:.3f}s)")
            prev = e
        if self.phones[-1][1] > dur + 0.05:
            raise SynthesisError(f"{self.voice.id}: phones end at {self.phones[-1][1]:.3f}s, audio at {dur:.3f}s")
        return self


def require_program(program: str, package: str) -> str:
    path = shutil.which(program)
    if path is None:
        raise EngineUnavailable(f"'{program}' not found: install the Debian package {package} (scripts/install-system.sh)")
    return path


def pcm16_to_float(data: np.ndarray) -> np.ndarray:
    return (data.astype(np.float32) / 32768.0).astype(np.float32)


def fill_gaps(phones: Phones, end: float) -> Phones:
    """Make the phone list cover [0, end] without holes: leading/trailing/inner gaps become silence.
    Engines' last segment may overrun the audio they wrote by a few frames: clip up to 0.25 s."""
    if phones and phones[-1][1] > end + 0.25:
        raise SynthesisError(f"phone timings end at {phones[-1][1]:.3f}s but the audio ends at {end:.3f}s")
    phones = [(min(s, end), min(e, end), p) for s, e, p in phones]
    out: Phones = []
    t = 0.0
    for s, e, p in phones:
        if s > t + 1e-4:
            out.append((t, s, ""))
        s = max(s, t)
        if e > s:
            out.append((s, e, p))
            t = e
    if end > t + 1e-4:
        out.append((t, end, ""))
    # Adjacent silences are one pause.
    merged: Phones = []
    for seg in out:
        if merged and seg[2] == "" and merged[-1][2] == "":
            merged[-1] = (merged[-1][0], seg[1], "")
        else:
            merged.append(seg)
    return merged


TIMEOUT_S = 300  # no engine needs minutes for one batch; a hung one must not stall the corpus


def run_program(args: list[str], what: str) -> subprocess.CompletedProcess:
    """Run an engine program, capturing its text output; a hang becomes a SynthesisError."""
    try:
        return subprocess.run(args, capture_output=True, text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise SynthesisError(f"{what}: {args[0]} did not finish within {TIMEOUT_S} s") from None


def call_in_fresh_fork(fn: Callable[[], object], crash_message: str):
    """Run `fn` in a child forked from this process and return its result (or raise its
    exception). Engines whose synthesis carries hidden state from one call to the next (noise
    generators, glottal phase) give the same output for the same input this way, because every
    call starts from the state of the never-used engine."""
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: send the result or the exception, exit without cleanup
        os.close(read_fd)
        try:
            payload = pickle.dumps(fn())
        except BaseException as exc:  # noqa: BLE001 - re-raised in the parent
            payload = pickle.dumps(exc)
        with os.fdopen(write_fd, "wb") as f:
            f.write(payload)
        os._exit(0)
    os.close(write_fd)
    with os.fdopen(read_fd, "rb") as f:
        payload = f.read()
    os.waitpid(pid, 0)
    if not payload:
        raise SynthesisError(crash_message)
    result = pickle.loads(payload)
    if isinstance(result, BaseException):
        raise result
    return result
