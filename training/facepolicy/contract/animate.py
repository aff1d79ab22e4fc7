"""`facepolicy animate in.wav -o out.npz`: animate an audio file with an exported model (ONNX
graphs on onnxruntime, through the reference streaming loop).

The .npz holds `vertices` (T, V, 3) float32 in metres at `fps`, `fps`, `sample_rate`, and
`template` (V, 3). Any common audio file: WAV/FLAC/OGG through libsndfile, anything else through
ffmpeg; any sample rate and channel count (mixed down and resampled)."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from .stream import add_sampling_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("audio", help="input audio file")
    p.add_argument("-o", "--out", required=True, help="output .npz")
    p.add_argument("--model", default="models/default", help="exported model folder")
    add_sampling_arguments(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)


def run(args) -> int:
    import numpy as np

    from .audio_io import AudioError, read_audio
    from .manifest import ManifestError
    from .runtimes import OnnxRuntime
    from .stream import gaussian_noise, run_stream

    out = Path(args.out)
    if out.suffix != ".npz":
        raise SystemExit(f"{out}: the output must be a .npz file")
    try:
        runtime = OnnxRuntime(args.model, threads=args.threads)
        audio = read_audio(args.audio, runtime.contract.sample_rate)
    except (AudioError, ManifestError) as exc:
        raise SystemExit(f"animate: {exc}") from exc
    result = run_stream(runtime, audio, ddim_steps=args.ddim_steps, noise=gaussian_noise(args.seed),
                        initial_noise_scale=args.initial_noise_scale)
    if result.clamped_actions:
        print(f"warning: {result.clamped_actions} actions were outside the inverse's domain and were clamped")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp.npz")
    np.savez_compressed(tmp, vertices=result.frames, fps=np.float32(runtime.contract.fps),
                        sample_rate=np.int32(runtime.contract.sample_rate), template=runtime.template)
    os.replace(tmp, out)
    print(f"{out}: {len(result.frames)} frames at {runtime.contract.fps:g} fps ({len(audio) / runtime.contract.sample_rate:.2f} s of audio)")
    return 0
