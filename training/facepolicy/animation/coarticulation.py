"""Dominance blending of viseme targets (Cohen & Massaro 1993): every phone's target pulls on
the mouth with a strength that decays exponentially before it (anticipation) and after it
(carry-over); each frame is the dominance-weighted mean of all targets. Bilabials then get a hard
lip seal, because a blend never quite closes the lips between two open vowels."""
from __future__ import annotations

import numpy as np

from ..speech.base import Phones
from ..template.arkit import ARKIT_INDEX, ARKIT_NAMES
from .visemes import VISEMES, viseme_segments

Segments = list[tuple[float, float, str]]  # (start_s, end_s, viseme)

# Shapes that open the lips; a sealed bilabial has none of them.
LIP_OPENERS = ("mouthLowerDown_L", "mouthLowerDown_R", "mouthUpperUp_L", "mouthUpperUp_R", "mouthFunnel",
               "mouthShrugUpper", "mouthShrugLower", "mouthRollUpper")


def viseme_track(phones: Phones) -> Segments:
    """Split phones into viseme segments (diphthongs into their two vowels)."""
    out: Segments = []
    for s, e, p in phones:
        parts = viseme_segments(p)
        for k, (frac, vis) in enumerate(parts):
            a = s + frac * (e - s)
            b = s + (parts[k + 1][0] if k + 1 < len(parts) else 1.0) * (e - s)
            if out and out[-1][2] == vis and abs(out[-1][1] - a) < 1e-9:
                out[-1] = (out[-1][0], b, vis)  # one segment for e.g. two adjacent bilabials
            else:
                out.append((a, b, vis))
    return out


def frame_times(n_frames: int, fps: float) -> np.ndarray:
    """Frame f covers [f/fps, (f+1)/fps); it shows the face at the middle of that interval."""
    return (np.arange(n_frames) + 0.5) / fps


def blend(segments: Segments, times: np.ndarray) -> np.ndarray:
    """(T, 52) ARKit weights: the dominance-weighted mean of the segments' poses."""
    if not segments:
        return np.zeros((len(times), len(ARKIT_NAMES)), np.float32)
    starts = np.array([s for s, _, _ in segments])[:, None]
    ends = np.array([e for _, e, _ in segments])[:, None]
    shapes = [VISEMES[v] for _, _, v in segments]
    alpha = np.array([sh.dominance for sh in shapes])[:, None]
    ant = np.array([sh.anticipation for sh in shapes])[:, None]
    car = np.array([sh.carryover for sh in shapes])[:, None]
    t = times[None, :]
    before = np.maximum(starts - t, 0.0)  # how long until the segment starts
    after = np.maximum(t - ends, 0.0)  # how long since it ended
    dom = alpha * np.exp(-ant * before - car * after)  # (N, T), full strength inside the segment
    poses = np.zeros((len(segments), len(ARKIT_NAMES)))
    for i, sh in enumerate(shapes):
        for name, w in sh.pose.items():
            poses[i, ARKIT_INDEX[name]] = w
    weights = (dom.T @ poses) / np.maximum(dom.sum(0), 1e-12)[:, None]
    return weights.astype(np.float32)


def bilabial_frames(segments: Segments, times: np.ndarray, fps: float) -> np.ndarray:
    """Indices of frames that must show sealed lips: frames whose centre lies in a /p b m/
    segment, or, for a bilabial shorter than a frame, the frame nearest its middle."""
    frames: set[int] = set()
    for s, e, v in segments:
        if v != "PP":
            continue
        inside = np.flatnonzero((times >= s) & (times < e))
        if len(inside):
            frames.update(inside.tolist())
        else:
            frames.add(int(np.clip(np.floor(0.5 * (s + e) * fps), 0, len(times) - 1)))
    return np.array(sorted(frames), dtype=np.int64)


def seal_lips(weights: np.ndarray, frames: np.ndarray, press: float = 0.3) -> np.ndarray:
    """Close the lips on `frames` whatever the jaw does: mouthClose cancels jawOpen at the lips."""
    w = weights.copy()
    if len(frames) == 0:
        return w
    # Neighbouring frames go halfway, so the seal does not snap the lips shut in one frame.
    near = np.setdiff1d(np.concatenate([frames - 1, frames + 1]), frames)
    near = near[(near >= 0) & (near < len(w))]
    for name in LIP_OPENERS:
        w[near, ARKIT_INDEX[name]] *= 0.5
    for name in LIP_OPENERS:
        w[frames, ARKIT_INDEX[name]] = 0.0
    w[frames, ARKIT_INDEX["mouthClose"]] = w[frames, ARKIT_INDEX["jawOpen"]]
    for name in ("mouthPress_L", "mouthPress_R"):
        w[frames, ARKIT_INDEX[name]] = np.maximum(w[frames, ARKIT_INDEX[name]], press)
    return w
