"""Blinks and brow/eye motion for the upper face, with statistics taken from the template's own
30 fps face-capture clip (Face Cap ships one): the blink's shape and depth, each channel's
resting level, its spread and how slowly it drifts (lag-1 autocorrelation)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..template.arkit import ARKIT_INDEX, ARKIT_NAMES
from .style import SpeakerStyle

# Slow-drifting upper-face channels, grouped so that left and right move together.
DRIFT_GROUPS = [("browInnerUp",), ("browDown_L", "browDown_R"), ("browOuterUp_L", "browOuterUp_R"),
                ("eyeSquint_L", "eyeSquint_R"), ("eyeWide_L", "eyeWide_R"), ("eyeLookDown_L", "eyeLookDown_R"),
                ("eyeLookUp_L", "eyeLookUp_R"), ("cheekSquint_L", "cheekSquint_R")]
BLINK = ("eyeBlink_L", "eyeBlink_R")

# Used when the template has no capture clip (a swapped head): a 200 ms blink, small drifts.
DEFAULT_BLINK = np.array([0.15, 0.8, 1.0, 0.85, 0.55, 0.3, 0.12], np.float32)


@dataclass
class ChannelStats:
    base: float  # resting level (10th percentile)
    spread: float  # standard deviation
    rho: float  # lag-1 autocorrelation at the corpus frame rate


@dataclass
class UpperFaceModel:
    blink_shape: np.ndarray  # (K,) weights of one blink, peak 1, at the corpus fps
    blink_depth: float  # peak eyeBlink weight of a blink
    channels: dict[str, ChannelStats]
    source: str

    @classmethod
    def from_capture(cls, weights: np.ndarray | None, capture_fps: float | None, fps: float) -> "UpperFaceModel":
        if weights is None or capture_fps is None or len(weights) < 30:
            chans = {n: ChannelStats(0.0, 0.05, 0.98) for g in DRIFT_GROUPS for n in g}
            return cls(DEFAULT_BLINK, 0.95, chans, "defaults (template has no capture clip)")
        w = np.asarray(weights, np.float64)
        blink = w[:, [ARKIT_INDEX[n] for n in BLINK]].max(1)
        shape, depth = _blink_shape(blink, capture_fps, fps)
        rest = blink < 0.3  # drift statistics without the blinks' eyelid-driven jumps
        chans = {}
        for group in DRIFT_GROUPS:
            for n in group:
                x = w[rest, ARKIT_INDEX[n]]
                base, spread = float(np.percentile(x, 10)), float(x.std())
                rho = float(np.corrcoef(x[:-1], x[1:])[0, 1]) if spread > 1e-6 else 0.98
                rho = float(np.clip(rho, 0.9, 0.995)) ** (capture_fps / fps)  # per corpus frame
                chans[n] = ChannelStats(base, spread, rho)
        return cls(shape, depth, chans, "template capture clip")

    def generate(self, n_frames: int, fps: float, rng: np.random.Generator, style: SpeakerStyle,
                 loud: np.ndarray) -> np.ndarray:
        out = np.zeros((n_frames, len(ARKIT_NAMES)), np.float32)
        # Drifts: one AR(1) process per group, plus a small independent part per side.
        for group in DRIFT_GROUPS:
            st = self.channels[group[0]]
            common = _ar1(n_frames, st.rho, rng)
            for n in group:
                s = self.channels[n]
                x = 0.85 * common + 0.15 * _ar1(n_frames, s.rho, rng)
                out[:, ARKIT_INDEX[n]] = np.clip(s.base + style.brow_activity * s.spread * x, 0.0, 1.0)
        # Brows rise on some emphatic (loud) onsets.
        rise = np.flatnonzero((loud[1:] > 0.75) & (loud[:-1] <= 0.75)) + 1
        bump = _bump(int(0.1 * fps), int(0.5 * fps))
        for f in rise:
            if rng.random() < style.brow_raise_prob:
                amp = rng.uniform(0.15, 0.35)
                for n, k in (("browInnerUp", 1.0), ("browOuterUp_L", 0.8), ("browOuterUp_R", 0.8)):
                    _add(out[:, ARKIT_INDEX[n]], f, amp * k * bump)
        # Blinks: a renewal process with gamma intervals around the speaker's rate.
        mean_gap = 60.0 / max(style.blink_rate, 1e-3) * fps
        t = rng.uniform(0.2, 1.0) * mean_gap
        while t < n_frames:
            depth = self.blink_depth * rng.uniform(0.9, 1.05)
            for n in BLINK:
                _add(out[:, ARKIT_INDEX[n]], int(t), depth * self.blink_shape)
            t += max(rng.gamma(2.0, mean_gap / 2.0), 0.25 * fps)
        return np.clip(out, 0.0, 1.0)


def _ar1(n: int, rho: float, rng: np.random.Generator) -> np.ndarray:
    """Unit-variance AR(1) noise (a discretised Ornstein-Uhlenbeck process)."""
    eps = rng.standard_normal(n) * np.sqrt(1 - rho * rho)
    x = np.empty(n)
    prev = rng.standard_normal()
    for i in range(n):
        prev = rho * prev + eps[i]
        x[i] = prev
    return x


def _bump(attack: int, decay: int) -> np.ndarray:
    up = np.sin(np.linspace(0, np.pi / 2, max(attack, 1))) ** 2
    down = np.cos(np.linspace(0, np.pi / 2, max(decay, 1))) ** 2
    return np.concatenate([up, down]).astype(np.float32)


def _add(track: np.ndarray, start: int, curve: np.ndarray) -> None:
    end = min(len(track), start + len(curve))
    if end > start >= 0:
        track[start:end] = np.maximum(track[start:end], curve[: end - start])


def _blink_shape(blink: np.ndarray, capture_fps: float, fps: float) -> tuple[np.ndarray, float]:
    """Average normalised blink, cut where the lid is back to within 20% of its rest, resampled."""
    peaks = [i for i in range(1, len(blink) - 1)
             if blink[i] >= 0.5 and blink[i] >= blink[i - 1] and blink[i] >= blink[i + 1]
             and blink[i] == blink[max(0, i - 5): i + 6].max()]
    if not peaks:
        return DEFAULT_BLINK, 0.95
    shapes, depths = [], []
    for p in peaks:
        rest = np.median(blink[max(0, p - 30): p + 30])
        lo = p
        while lo > 0 and blink[lo - 1] > rest + 0.2 * (blink[p] - rest):
            lo -= 1
        hi = p
        while hi + 1 < len(blink) and blink[hi + 1] > rest + 0.2 * (blink[p] - rest):
            hi += 1
        seg = (blink[lo - 1: hi + 2] - rest) / max(blink[p] - rest, 1e-6)
        shapes.append(np.clip(seg, 0, 1))
        depths.append(blink[p])
    seg = max(shapes, key=len)  # one representative; the clip has few blinks
    src_t = np.arange(len(seg)) / capture_fps
    dst_t = np.arange(0, src_t[-1] + 1e-9, 1 / fps)
    return np.interp(dst_t, src_t, seg).astype(np.float32), float(np.mean(depths))
