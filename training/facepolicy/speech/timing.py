"""Timing corrections shared by the engines."""
from __future__ import annotations

import numpy as np

from .base import Phones

# Plosives and affricates (IPA first letter); their closure is silent or nearly so.
STOP_LETTERS = set("pbtdkɡgqcɟʈɖɢ")


def is_stop(phone: str) -> bool:
    return bool(phone) and phone[0] in STOP_LETTERS


def frame_rms(audio: np.ndarray, sample_rate: int, hop_s: float = 0.005) -> tuple[np.ndarray, int]:
    hop = max(1, int(round(hop_s * sample_rate)))
    n = len(audio) // hop
    frames = audio[: n * hop].astype(np.float64).reshape(n, hop)
    return np.sqrt(np.mean(frames**2, axis=1)), hop


def move_stop_onsets(phones: Phones, audio: np.ndarray, sample_rate: int, max_closure: float = 0.12,
                     after_pause: float = 0.06, quiet: float = 0.08, keep_previous: float = 0.35) -> Phones:
    """Move each stop's start back over the quiet closure before its release.

    Engines that time a stop at its burst (espeak-ng) leave the 20-120 ms closure labelled as the
    previous phone, so lips would close for /p b m/ only after the sound has started. We walk back
    from the labelled start while the signal stays below `quiet` x the loud (95th percentile)
    level, never taking more than `max_closure` nor more than (1 - keep_previous) of the previous
    phone. After a pause the closure is inaudible, so we take a typical `after_pause` closure."""
    if not phones:
        return phones
    rms, hop = frame_rms(audio, sample_rate)
    if len(rms) == 0 or not np.any(rms > 0):
        return list(phones)
    threshold = quiet * np.percentile(rms[rms > 0], 95)
    out = list(phones)
    for i in range(1, len(out)):
        s, e, p = out[i]
        if not is_stop(p):
            continue
        ps, pe, pp = out[i - 1]
        if pp == "":
            new_s = max(ps, s - after_pause)
        else:
            limit = max(ps + keep_previous * (pe - ps), s - max_closure)
            frame = int(s * sample_rate) // hop  # frame that starts at or before the release
            t = s
            while frame - 1 >= 0 and t - hop / sample_rate >= limit and rms[frame - 1] < threshold:
                frame -= 1
                t = frame * hop / sample_rate
            new_s = t
        if new_s < s:
            out[i - 1] = (ps, new_s, pp)
            out[i] = (new_s, e, p)
    return [seg for seg in out if seg[1] > seg[0]]
