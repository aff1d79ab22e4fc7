"""Speed of one policy step of an exported model on native onnxruntime (a printed table, not a test):

    python -m facepolicy.policy.benchmark models/default --threads 2 --steps 2 4 8
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def time_call(fn, repeat: int) -> float:
    fn()
    fn()
    samples = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t)
    return float(np.median(samples)) * 1000


def main(argv=None) -> int:
    from .package import OnnxRuntime
    from .stream import PolicyStream

    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("model")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--steps", type=int, nargs="+", default=[4])
    p.add_argument("--repeat", type=int, default=30)
    a = p.parse_args(argv)
    rt = OnnxRuntime(a.model, threads=a.threads)
    cfg = rt.cfg
    rng = np.random.default_rng(0)
    window = (rng.standard_normal(cfg.audio_window) * 0.1).astype(np.float32)
    feats = rt.encode_audio(window)
    obs = rt.observe(np.repeat(rt.template[None], cfg.n_obs, 0), feats)
    noisy = rng.standard_normal((cfg.horizon, cfg.action_channels)).astype(np.float32)
    audio_ms = time_call(lambda: rt.encode_audio(window), a.repeat)
    perc_ms = time_call(lambda: rt.observe(np.repeat(rt.template[None], cfg.n_obs, 0), feats), a.repeat)
    den_ms = time_call(lambda: rt.predict_noise(noisy, cfg.train_timesteps - 1, obs), a.repeat)
    audio = (rng.standard_normal(cfg.sample_rate * 10) * 0.1).astype(np.float32)
    print(f"model {a.model}, onnxruntime CPU, {a.threads} threads, median of {a.repeat}")
    print("| part | ms |\n|---|---|")
    print(f"| audio encoder | {audio_ms:.2f} |\n| perception | {perc_ms:.2f} |\n| denoiser (1 call) | {den_ms:.2f} |")
    print("\n| DDIM steps K | policy step (ms, measured) | real-time factor (step / 8 frames of audio) |\n|---|---|---|")
    for k in a.steps:
        loop = PolicyStream(rt, steps=k)
        ms = time_call(lambda: loop.step(audio), a.repeat)
        print(f"| {k} | {ms:.2f} | {ms / (1000 * cfg.n_act / cfg.fps):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
