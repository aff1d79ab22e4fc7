"""What the real-voice check (real_voice.py) measures on a lip-gap track (mm above the neutral
face's gap, per frame) against the word's phones: closures on /p b m/, false closures, vowel
opening, rest after the word, and why the face moves in silence."""
from __future__ import annotations

import math

import numpy as np

CLOSED_MM = 1.0  # lips count as closed within 1 mm of the neutral face's gap (the reference's p b m reach -0.4 mm)
WINDOW_FRAMES = 2  # +- 67 ms around a bilabial phone
MIN_CLOSURE_S = 0.030  # shorter predicted closures are not counted (they were mostly false in a real-voice probe)
VOWEL_VISEMES = ("aa", "E", "I", "O", "U")
GLIDES = ("j", "w", "ʍ")  # labelled with vowel visemes, but not vowels: the mouth is nearly closed


def phone_frames(start_s: float, end_s: float, fps: float, n_frames: int) -> np.ndarray:
    """Frames whose time n / fps lies in [start, end); a phone shorter than a frame gets its nearest one."""
    f = np.arange(math.ceil(start_s * fps - 1e-9), math.ceil(end_s * fps - 1e-9))
    if len(f) == 0:
        f = np.array([round(0.5 * (start_s + end_s) * fps)])
    return f[(f >= 0) & (f < n_frames)]


def closure_caught(gap_mm: np.ndarray, frames: np.ndarray, threshold_mm: float = CLOSED_MM,
                   window: int = WINDOW_FRAMES) -> bool:
    """Did the lips close (gap <= threshold) anywhere in the phone's frames +- window?"""
    if len(frames) == 0:
        return False
    lo, hi = max(int(frames.min()) - window, 0), min(int(frames.max()) + window + 1, len(gap_mm))
    return bool(lo < hi and np.min(gap_mm[lo:hi]) <= threshold_mm)


def closed_runs(gap_mm: np.ndarray, threshold_mm: float = CLOSED_MM) -> list[tuple[int, int]]:
    """Maximal runs [a, b) of frames with the lips closed."""
    closed = np.concatenate([[False], gap_mm <= threshold_mm, [False]])
    edges = np.flatnonzero(np.diff(closed.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def false_closures(gap_mm: np.ndarray, allowed: np.ndarray, fps: float, threshold_mm: float = CLOSED_MM) -> int:
    """Closed runs of at least MIN_CLOSURE_S that touch no allowed frame (a bilabial's window,
    a pause, the silence around the word)."""
    min_frames = max(1, math.ceil(MIN_CLOSURE_S * fps - 1e-9))
    return sum(1 for a, b in closed_runs(gap_mm, threshold_mm) if b - a >= min_frames and not allowed[a:b].any())


def is_bilabial(phone: str) -> bool:
    from ..animation.visemes import phone_viseme

    return bool(phone) and phone_viseme(phone) == "PP"


def is_vowel(phone: str) -> bool:
    from ..animation.visemes import _clean, phone_viseme

    return bool(phone) and phone_viseme(phone) in VOWEL_VISEMES and _clean(phone) not in GLIDES


def word_measures(gap_mm: np.ndarray, ref_gap_mm: np.ndarray, phones, fps: float) -> dict:
    """Closure, opening and tracking numbers of one word's gap track against its phones."""
    from .metrics import track_correlation

    n = len(ref_gap_mm)
    gap = gap_mm[:n]
    allowed = np.zeros(n, bool)
    spoken = [(a, b, p) for a, b, p in phones if p]
    if spoken:  # the silence before and after the word is rest, where closed lips are right
        allowed[: phone_frames(0.0, spoken[0][0], fps, n).max(initial=-1) + 1] = True
        allowed[phone_frames(spoken[-1][1], n / fps + 1.0, fps, n).min(initial=n):] = True
    caught, medial, min_gap, bil_frames, vow_frames = [], [], [], [], []
    for i, (a, b, p) in enumerate(phones):
        f = phone_frames(a, b, fps, n)
        if len(f) == 0:
            continue
        if not p:
            allowed[f] = True
        elif is_bilabial(p):
            lo, hi = max(int(f.min()) - WINDOW_FRAMES, 0), min(int(f.max()) + WINDOW_FRAMES + 1, n)
            caught.append(closure_caught(gap, f))
            # After a spoken phone the lips must close from open; a word-initial one starts from rest.
            medial.append(i > 0 and bool(phones[i - 1][2]))
            min_gap.append(float(np.min(gap[lo:hi])))
            allowed[lo:hi] = True
            bil_frames.append(f)
        elif is_vowel(p):
            vow_frames.append(f)
    return {"bilabials": caught, "medial": medial, "bilabial_min_gap": min_gap,
            "bilabial_gap": gap[np.concatenate(bil_frames)] if bil_frames else np.zeros(0),
            "vowel_gap": gap[np.concatenate(vow_frames)] if vow_frames else np.zeros(0),
            "false_closures": false_closures(gap, allowed, fps), "speech_s": sum(b - a for a, b, _ in spoken),
            "gap_r": track_correlation(gap, ref_gap_mm)}


def rest_measures(frames: np.ndarray, template: np.ndarray, lip: np.ndarray, start: int) -> dict:
    """The lips from frame `start` on: distance from the template and per-frame motion (mm)."""
    f = frames[:, lip].astype(np.float64)
    offset = np.linalg.norm(f[start:] - template[lip], axis=-1).max(axis=-1) * 1e3
    motion = np.linalg.norm(np.diff(f[start - 1:], axis=0), axis=-1).max(axis=-1) * 1e3
    return {"offset": offset, "motion": motion}


def pooled(per_word: list[dict], rest: list[dict], rest_gap: list[np.ndarray]) -> dict:
    """One method under one condition: the table's numbers, pooled over words."""
    caught = [c for w in per_word for c in w["bilabials"]]
    medial = [c for w in per_word for c, m in zip(w["bilabials"], w["medial"]) if m]
    medial_gap = [g for w in per_word for g, m in zip(w["bilabial_min_gap"], w["medial"]) if m]
    speech_s = sum(w["speech_s"] for w in per_word)
    cat = lambda key: np.concatenate([w[key] for w in per_word]) if per_word else np.zeros(0)
    out = {
        "bilabials": len(caught),
        "caught_pct": 100.0 * float(np.mean(caught)) if caught else None,
        "medial_bilabials": len(medial),
        "medial_caught_pct": 100.0 * float(np.mean(medial)) if medial else None,
        "medial_min_gap_mm": float(np.median(medial_gap)) if medial else None,
        "false_per_10s": 10.0 * sum(w["false_closures"] for w in per_word) / speech_s if speech_s else None,
        "bilabial_min_gap_mm": float(np.median([m for w in per_word for m in w["bilabial_min_gap"]])) if caught else None,
        "bilabial_gap_mm": float(np.median(cat("bilabial_gap"))) if caught else None,
        "vowel_gap_mm": float(np.median(cat("vowel_gap"))) if len(cat("vowel_gap")) else None,
        "gap_r": float(np.mean([w["gap_r"] for w in per_word])),
    }
    if rest:
        offset = np.concatenate([r["offset"] for r in rest])
        out.update({"rest_offset_p50_mm": float(np.median(offset)), "rest_offset_max_mm": float(offset.max()),
                    "rest_motion_p95_mm": float(np.percentile(np.concatenate([r["motion"] for r in rest]), 95)),
                    "rest_gap_p50_mm": float(np.median(np.concatenate(rest_gap)))})
    return out


def silence_dynamics(steps: list[dict], frames: np.ndarray, template: np.ndarray, lip: np.ndarray,
                     contract, start: int) -> dict:
    """Why the face moves in silence: per tail frame n >= start, the model's own push G(a^n)
    against the leak's pull lambda (x^n - template), on the lips (largest vertex, mm), plus the
    part of the push that persists over the tail (its mean) and the part that changes."""
    from ..contract import actions as A
    from ..contract.windows import executed_rows

    cfg = contract
    executed = [s["actions"][executed_rows(cfg)].reshape(cfg.n_act, cfg.vertex_count, 3) for s in steps]
    d = A.unscale(np.concatenate(executed), cfg.eps, cfg.beta, strict=False)  # D^n moves x^n to x^{n+1}
    n = min(len(d), len(frames) - 1)
    d, x = d[start:n, lip].astype(np.float64), frames[start:n, lip].astype(np.float64)
    lip_max = lambda v: np.linalg.norm(v, axis=-1).max(axis=-1) * 1e3
    mean_push = d.mean(axis=0)
    # Frame n is made by the step that started at c = n - 1 - (n - 1) % n_act; the first frame of
    # each step is where a fresh diffusion sample takes over from the previous one.
    n_idx = np.arange(start + 1, n + 1)
    motion = lip_max(frames[start + 1:n + 1, lip].astype(np.float64) - frames[start:n, lip])
    first = (n_idx - 1) % cfg.n_act == 0
    return {"push": lip_max(d), "pull": lip_max(cfg.leak * (x - template[lip])),
            "motion_step_start": motion[first], "motion_within_step": motion[~first],
            "persistent_push_mm": float(lip_max(mean_push[None])[0]),
            "changing_push": lip_max(d - mean_push), "hold_offset_mm": float(lip_max(mean_push[None] / cfg.leak)[0])}
