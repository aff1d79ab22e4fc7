"""Streaming as the browser does it: audio arrives in blocks (an AudioWorklet delivers 128
samples at a time) and a policy step runs as soon as its audio window is complete. The report
checks that this gives exactly the frames of offline inference over the whole clip, on the same
noise: the loop never reads audio that has not arrived, and never reads it differently."""
from __future__ import annotations

import numpy as np

from ..contract.stream import PolicyStream, gaussian_noise, run_stream
from ..contract.windows import frames_for_samples, policy_steps, samples_needed


def run_incremental(runtime, audio: np.ndarray, block: int, noise, n_frames: int | None = None) -> np.ndarray:
    """Frames x^0 .. x^{T-1} from feeding `audio` in blocks of `block` samples."""
    if block < 1:
        raise ValueError(f"block must be at least 1 sample, got {block}")
    audio = np.asarray(audio, np.float32)
    cfg = runtime.contract
    t = n_frames or frames_for_samples(cfg, len(audio))
    needed = policy_steps(cfg, t)
    loop = PolicyStream(runtime, noise=noise)
    out = [loop.template[None]]
    for end in range(block, len(audio) + block, block):
        received = audio[: min(end, len(audio))]
        while loop.step_index < needed and samples_needed(cfg, loop.c) <= len(received):
            out.append(loop.step(received))
    while loop.step_index < needed:  # the clip has ended: the rest of the last window is silence
        out.append(loop.step(audio))
    return np.concatenate(out)[:t]


def stream_offline_difference(runtime, audio: np.ndarray, noise_seed: int, block: int = 128,
                              n_frames: int | None = None) -> float:
    """Largest |streaming - offline| vertex coordinate difference (metres), same noise."""
    streamed = run_incremental(runtime, audio, block, gaussian_noise(noise_seed), n_frames)
    offline = run_stream(runtime, audio, noise=gaussian_noise(noise_seed), n_frames=n_frames).frames
    if streamed.shape != offline.shape:
        raise AssertionError(f"streaming made {streamed.shape[0]} frames, offline {offline.shape[0]}")
    return float(np.abs(streamed - offline).max())
