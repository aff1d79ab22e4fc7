"""The aligner: audio + the phones said in it (IPA) -> each phone's start and end.

    from facepolicy.aligner import load_aligner
    aligner = load_aligner()                          # data/aligner/refined.pt, else aligner.pt
    aligner.align(audio, 16000, ["h", "ə", "l", "oʊ", "", "w", "ɜː", "l", "d"])
    # -> [(0.0, 0.12, ""), (0.12, 0.19, "h"), ...]    seconds; "" = silence

'' entries in the phone list are optional pauses (between words, say); a pause is always allowed
at both ends. The output covers the whole audio, in order; pauses the audio has no room for are
left out."""
from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import torch
from scipy.signal import resample_poly

from ..speech.timing import move_stop_onsets
from .classes import CLASSES, N_CLASSES
from .model import SAMPLE_RATE, FrameClassifier, ModelConfig, prepare_audio
from .viterbi import align_scores

REPO = Path(__file__).resolve().parents[3]
DEFAULT_CHECKPOINT = REPO / "data" / "aligner" / "aligner.pt"  # `facepolicy aligner train`
REFINED_CHECKPOINT = REPO / "data" / "aligner" / "refined.pt"  # `facepolicy aligner refine`: preferred when present


class AlignerError(RuntimeError):
    """The aligner cannot run: a missing or foreign checkpoint; the message says what to do."""


class Aligner:
    # Defaults as `facepolicy aligner check` chose them on festvox-ru's dev utterances: scores are
    # log posterior - 0.8 log prior, and a phone lasts at least 50 ms (its states share them), which
    # cut the gross errors more than it cost the short phones. A checkpoint may carry its own.
    def __init__(self, model: FrameClassifier, log_prior: np.ndarray, prior_scale: float = 0.8, min_frames: int = 5,
                 stop_onsets: bool = False):
        self.model = model.eval()
        self.log_prior = np.asarray(log_prior, np.float64)
        self.prior_scale = prior_scale
        self.min_frames = min_frames
        self.stop_onsets = stop_onsets
        self.hop_s = model.config.hop / SAMPLE_RATE

    def log_posteriors(self, audio: np.ndarray, sample_rate: int) -> np.ndarray:
        """(T, n_classes) log class posteriors per 10 ms frame of 16 kHz-resampled mono audio."""
        x = to_16k(audio, sample_rate)
        with torch.no_grad():
            logits = self.model(torch.from_numpy(prepare_audio(x))[None], torch.tensor([len(x)]))[0]
            return torch.log_softmax(logits.double(), -1).numpy()

    def align_indexed(self, audio: np.ndarray, sample_rate: int, phones: list[str],
                      log_post: np.ndarray | None = None) -> list[tuple[float, float]]:
        """(start_s, end_s) for every entry of `phones`, in order; an optional pause the path
        skipped gets a zero-length span at the boundary of its neighbours."""
        duration = len(audio) / sample_rate
        if log_post is None:
            log_post = self.log_posteriors(audio, sample_rate)
        norm, origin = normalise(phones)
        scores = log_post - self.prior_scale * self.log_prior[None, :]
        segs = align_scores(scores, norm, self.hop_s, duration, self.min_frames)
        spans: list[tuple[float, float] | None] = [None] * len(phones)
        for s, e, k in segs:
            if origin[k] >= 0:
                spans[origin[k]] = (s, min(e, duration))
        if self.stop_onsets:
            moved = move_stop_onsets([(s, e, norm[k]) for s, e, k in segs], np.asarray(audio, np.float32), sample_rate)
            if len(moved) == len(segs):
                for (s, e, _), (_, _, k) in zip(moved, segs):
                    if origin[k] >= 0:
                        spans[origin[k]] = (s, e)
        # Skipped pauses sit where their neighbours meet; consecutive pauses collapse to one.
        t = 0.0
        for i in range(len(spans)):
            if spans[i] is None:
                spans[i] = (t, t)
            t = spans[i][1]
        return spans  # type: ignore[return-value]

    def align(self, audio: np.ndarray, sample_rate: int, phones: list[str]) -> list[tuple[float, float, str]]:
        """[(start_s, end_s, ipa)] covering the audio, "" = silence (the pauses it found)."""
        if not any(p != "" for p in phones):
            return [(0.0, len(audio) / sample_rate, "")]
        spans = self.align_indexed(audio, sample_rate, phones)
        duration = len(audio) / sample_rate
        out: list[tuple[float, float, str]] = []
        for (s, e), p in zip(spans, phones):
            if e > s:
                out.append((float(s), float(e), p))
        if not out or out[0][0] > 0:
            out.insert(0, (0.0, out[0][0] if out else duration, ""))
        if out[-1][1] < duration - 1e-9:
            out.append((out[-1][1], duration, ""))
        merged: list[tuple[float, float, str]] = []
        for seg in out:  # adjacent pauses (an edge pause beside a given one) as one
            if merged and seg[2] == "" and merged[-1][2] == "":
                merged[-1] = (merged[-1][0], seg[1], "")
            else:
                merged.append(seg)
        return merged


def normalise(phones: list[str]) -> tuple[list[str], list[int]]:
    """The HMM's phone list (an optional pause at both ends, never two in a row) and, per entry,
    the index in `phones` it stands for, -1 for a pause added at an end."""
    norm, origin = [""], [-1]
    for j, p in enumerate(phones):
        if p == "" and norm[-1] == "":
            if origin[-1] == -1:
                origin[-1] = j  # the caller's own leading pause
            continue
        norm.append(p)
        origin.append(j)
    if norm[-1] != "":
        norm.append("")
        origin.append(-1)
    return norm, origin


def to_16k(audio: np.ndarray, sample_rate: int) -> np.ndarray:
    x = np.asarray(audio, np.float32)
    if x.ndim == 2:
        x = x.mean(axis=1)
    if sample_rate != SAMPLE_RATE:
        r = Fraction(SAMPLE_RATE, int(sample_rate))
        x = resample_poly(x, r.numerator, r.denominator).astype(np.float32)
    return x


def load_aligner(path: str | Path | None = None, **options) -> Aligner:
    """The aligner stored at `path` (default: data/aligner/refined.pt if refinement made one, else
    data/aligner/aligner.pt). Options: prior_scale, min_frames, stop_onsets (default: the
    checkpoint's own tuned settings, if any)."""
    if path is None:
        path = REFINED_CHECKPOINT if REFINED_CHECKPOINT.is_file() else DEFAULT_CHECKPOINT
    path = Path(path)
    if not path.is_file():
        raise AlignerError(f"no aligner checkpoint at {path}; train one with `facepolicy aligner train` "
                           f"(about 20 CPU minutes on the synthetic corpus data/corpus-default)")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise AlignerError(f"{path}: unreadable aligner checkpoint ({exc}); retrain with `facepolicy aligner train`") from exc
    if not isinstance(ck, dict) or ck.get("format") != "facepolicy-aligner":
        raise AlignerError(f"{path}: not an aligner checkpoint; train one with `facepolicy aligner train`")
    if ck["classes"] != CLASSES:
        raise AlignerError(f"{path}: trained on another phone-class inventory ({len(ck['classes'])} classes, this code "
                           f"has {N_CLASSES}); retrain with `facepolicy aligner train`")
    model = FrameClassifier(ModelConfig(**ck["model_config"]))
    model.load_state_dict(ck["model"])
    settings = {**ck.get("align_settings", {}), **options}
    return Aligner(model, np.array(ck["log_prior"]), **settings)
