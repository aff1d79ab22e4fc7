"""Phones + audio -> per-frame ARKit weights (and viseme ids) for one utterance."""
from __future__ import annotations

import numpy as np

from ..speech.base import Phones
from ..template.arkit import ARKIT_INDEX, ARKIT_NAMES
from .coarticulation import bilabial_frames, blend, frame_times, seal_lips, viseme_track
from .loudness import loudness
from .style import SpeakerStyle
from .upper_face import UpperFaceModel
from .visemes import VISEME_ID

ROUNDING = ("mouthFunnel", "mouthPucker")
SPREADING = ("mouthStretch_L", "mouthStretch_R", "mouthSmile_L", "mouthSmile_R")
MOUTH = [i for i, n in enumerate(ARKIT_NAMES) if n.startswith(("mouth", "jaw", "tongue"))]


def n_frames_for(n_samples: int, sample_rate: int, fps: float) -> int:
    return max(1, int(round(n_samples / sample_rate * fps)))


def frame_visemes(phones: Phones, n_frames: int, fps: float) -> np.ndarray:
    """(T,) int64 viseme id of the segment under each frame's centre."""
    ids = np.zeros(n_frames, np.int64)
    times = frame_times(n_frames, fps)
    for s, e, v in viseme_track(phones):
        ids[(times >= s) & (times < e)] = VISEME_ID[v]
    return ids


def animate(phones: Phones, audio: np.ndarray, sample_rate: int, fps: float, style: SpeakerStyle,
            upper: UpperFaceModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(weights (T, 52) float32 in [0, 1], viseme ids (T,) int64)."""
    n = n_frames_for(len(audio), sample_rate, fps)
    times = frame_times(n, fps)
    segments = viseme_track(phones)
    w = blend(segments, times)

    # Speaker style on the mouth.
    w[:, MOUTH] *= style.articulation
    for name in ROUNDING:
        w[:, ARKIT_INDEX[name]] *= style.rounding
    for name in SPREADING:
        w[:, ARKIT_INDEX[name]] *= style.spread
    loud = loudness(audio, sample_rate, fps, n)
    # Loud syllables open the jaw further, quiet ones less: gain 1 at a typical vowel's loudness (0.7).
    jaw_gain = style.jaw * (1.0 + style.jaw_loudness * (loud - 0.7))
    for name in ("jawOpen", "mouthLowerDown_L", "mouthLowerDown_R"):
        w[:, ARKIT_INDEX[name]] *= jaw_gain
    for name in ("mouthSmile_L", "mouthSmile_R"):
        w[:, ARKIT_INDEX[name]] += style.smile_bias
    for k, name in enumerate(ARKIT_NAMES):
        if name.endswith("_L") and k in MOUTH:
            w[:, k] *= 1.0 + style.asymmetry
            w[:, ARKIT_INDEX[name[:-2] + "_R"]] *= 1.0 - style.asymmetry
    w = np.clip(w, 0.0, 1.0)
    # Bilabials last, so that nothing above reopens them.
    w = seal_lips(w, bilabial_frames(segments, times, fps))

    face = upper.generate(n, fps, rng, style, loud)
    non_mouth = [i for i in range(len(ARKIT_NAMES)) if i not in MOUTH]
    w[:, non_mouth] = np.maximum(w[:, non_mouth], face[:, non_mouth])
    visemes = frame_visemes(phones, n, fps)
    return np.clip(w, 0.0, 1.0).astype(np.float32), visemes
