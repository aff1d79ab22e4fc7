"""The one indexing convention of a policy step (docs/model-contract.md §6), used by training,
evaluation, the reference streaming loop, export and (through the manifest) the browser.
Frame n is the face at time n / fps; x^0 and every x^n with n < 0 is the template. The step at
current frame c observes x^{c-N_obs+1} .. x^c, its horizon row h is action a^{c-(N_obs-1)+h}, and it
executes rows N_obs-1 .. N_obs-2+N_act, emitting x^{c+1} .. x^{c+N_act}.

Every function takes `w`: anything with the window fields (fps, sample_rate, horizon, n_obs,
n_act, audio_left, audio_window): a contract.manifest.Contract or a model.config.ModelConfig."""
from __future__ import annotations

import math

import numpy as np


def window_length(fps: float, sample_rate: int, horizon: int, audio_left: int, audio_right: int) -> int:
    """W = audio_left + ceil(H * sample_rate / fps) + audio_right: samples one step reads."""
    return audio_left + math.ceil(horizon * sample_rate / fps) + audio_right


def lookahead_samples(w) -> int:
    """Audio a step needs after the time of its first emitted frame (manifest `windows.lookahead_samples`)."""
    return w.audio_window - w.audio_left - math.floor(w.n_obs * w.sample_rate / w.fps)


def first_horizon_frame(w, c: int) -> int:
    return c - (w.n_obs - 1)


def audio_window_start(w, c: int) -> int:
    # Python's round() rounds halves to even; floor(x + 0.5) is what every runtime can reproduce.
    return math.floor(first_horizon_frame(w, c) * w.sample_rate / w.fps + 0.5) - w.audio_left


def audio_window(w, audio: np.ndarray, c: int) -> np.ndarray:
    """The step's audio samples, zero outside [0, len(audio))."""
    start = audio_window_start(w, c)
    out = np.zeros(w.audio_window, np.float32)
    lo, hi = max(start, 0), min(start + w.audio_window, len(audio))
    if hi > lo:
        out[lo - start:hi - start] = audio[lo:hi]
    return out


def frames_for_samples(w, n_samples: int) -> int:
    """Output frames for an input of n_samples: x^0 .. x^{T-1} with T = ceil(n * fps / sr)."""
    return max(1, math.ceil(n_samples * w.fps / w.sample_rate - 1e-9))


def frame_at(w, seconds: float) -> int:
    """The first frame at or after time `seconds`."""
    return math.ceil(seconds * w.fps)


def policy_steps(w, n_frames: int) -> int:
    """Steps needed so that x^1 .. x^{n_frames-1} are all emitted."""
    return math.ceil((n_frames - 1) / w.n_act) if n_frames > 1 else 0


def samples_needed(w, c: int) -> int:
    """Input samples that must have arrived before the step at frame c can run (streaming)."""
    return audio_window_start(w, c) + w.audio_window


def executed_rows(w) -> slice:
    """The horizon rows a step executes: [N_obs - 1, N_obs - 1 + N_act)."""
    return slice(w.n_obs - 1, w.n_obs - 1 + w.n_act)


def feature_positions(w) -> np.ndarray:
    """Where each horizon frame's feature is centred, in samples from the window start."""
    return w.audio_left + (np.arange(w.horizon) + 0.5) * (w.sample_rate / w.fps)


def padded_states(vertices: np.ndarray, template: np.ndarray, first: int, count: int) -> np.ndarray:
    """States x^first .. x^{first+count-1}: the template before frame 0, the last frame after the end.
    (x^0 itself is the sequence's frame 0 in training; at run time it is the template.)"""
    t = vertices.shape[0]
    idx = np.arange(first, first + count)
    out = vertices[np.clip(idx, 0, t - 1)].copy()
    out[idx < 0] = template
    return out
