"""Training examples for the aligner's acoustic model: a corpus's audio with its exact phone
timings as 10 ms frame classes, drawn with the corpus's microphone augmentation."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf

from ..datasets.augment import augment, pad_with_silence
from ..datasets.base import Sequence
from .classes import SILENCE_ID, WILDCARD, phone_states

IGNORE = -100  # frame label the loss skips


@dataclass
class Utterance:
    id: str
    audio: np.ndarray  # (S,) 16 kHz, int16 (as stored, half the memory) or float32

    def samples(self) -> np.ndarray:
        if self.audio.dtype == np.int16:
            return self.audio.astype(np.float32) / 32768.0
        return self.audio.astype(np.float32)
    phones: list[tuple[float, float, str]]  # (start_s, end_s, IPA), '' = silence


def read_corpus(root: str | Path, split: str, limit: int | None = None) -> list[Utterance]:
    """Every utterance of a corpus split (audio and track phones only; no face)."""
    root = Path(root)
    manifest = json.loads((root / "manifest.json").read_text())
    if int(manifest["sample_rate"]) != 16000:
        raise ValueError(f"{root}: the aligner needs a 16 kHz corpus, this one is {manifest['sample_rate']} Hz")
    voices = set(manifest["splits"][split])
    ids = sorted(k for k, s in manifest["sequences"].items() if s["voice"] in voices)
    if limit is not None:
        ids = ids[:limit]
    out = []
    for sid in ids:
        audio, sr = sf.read(root / "wav" / f"{sid}.wav", dtype="int16", always_2d=False)
        with np.load(root / "tracks" / f"{sid}.npz", allow_pickle=False) as z:
            phones = [(float(s), float(e), str(p)) for s, e, p in zip(z["phone_start"], z["phone_end"], z["phone"])]
        out.append(Utterance(sid, audio, phones))
    return out


def frame_labels(phones: list[tuple[float, float, str]], n_frames: int, hop_s: float = 0.01) -> np.ndarray:
    """(n_frames,) class id of the state covering each frame's centre: a phone's states share
    its span equally; frames outside every phone are silence, WILDCARD states are IGNORE."""
    labels = np.full(n_frames, SILENCE_ID, np.int64)
    centres = (np.arange(n_frames) + 0.5) * hop_s
    for s, e, p in phones:
        states = phone_states(p)
        if not states or e <= s:
            continue
        lo, hi = np.searchsorted(centres, [s, e])
        if hi <= lo:
            continue
        k = len(states)
        part = np.minimum(((centres[lo:hi] - s) / (e - s) * k).astype(np.int64), k - 1)
        labels[lo:hi] = [IGNORE if states[j] == WILDCARD else states[j] for j in part]
    return labels


def draw_example(utt: Utterance, rng: np.random.Generator, augmented: bool = True, max_s: float = 6.0,
                 p_pad: float = 0.5) -> tuple[np.ndarray, list[tuple[float, float, str]]]:
    """One training view of an utterance: silence padding (p_pad), microphone augmentation, then
    a random crop of at most max_s seconds. Returns (audio, phones) in the crop's time."""
    audio, phones = utt.samples(), utt.phones
    if augmented:
        frames = max(1, int(round(len(audio) / 16000 * 30)))
        seq = Sequence(id=utt.id, speaker="", language="", audio=audio, vertices=np.zeros((frames, 1, 3), np.float32),
                       phones=phones)
        if rng.random() < p_pad:
            seq = pad_with_silence(seq, rng, np.zeros((1, 3), np.float32))
        seq = augment(seq, rng)
        audio, phones = seq.audio, seq.phones
    n = int(max_s * 16000)
    if len(audio) > n:
        start = int(rng.integers(0, len(audio) - n + 1))
        t0 = start / 16000
        audio = audio[start:start + n]
        phones = [(max(s - t0, 0.0), min(e - t0, max_s), p) for s, e, p in phones if e > t0 and s < t0 + max_s]
    return audio, phones


def make_batch(examples: list[tuple[np.ndarray, list[tuple[float, float, str]]]], hop: int = 160,
               rng: np.random.Generator | None = None):
    """-> audio (B, S) float32 zero-padded, lengths (B,), labels (B, T) with IGNORE past each end."""
    from .model import prepare_audio

    rng = rng if rng is not None else np.random.default_rng(0)
    audios = [prepare_audio(a, rng) for a, _ in examples]
    S = max(len(a) for a in audios)
    T = max(1, -(-S // hop))
    audio = np.zeros((len(audios), S), np.float32)
    labels = np.full((len(audios), T), IGNORE, np.int64)
    lengths = np.zeros(len(audios), np.int64)
    for i, (a, (_, phones)) in enumerate(zip(audios, examples)):
        audio[i, : len(a)] = a
        lengths[i] = len(a)
        n = max(1, -(-len(a) // hop))
        labels[i, :n] = frame_labels(phones, n, hop / 16000)
    return audio, lengths, labels
