"""`facepolicy animate in.wav -o out.npz`: animate an audio file with an exported model (ONNX
graphs on onnxruntime, through the reference streaming loop).

The .npz holds `vertices` (T, V, 3) float32 in metres at `fps`, `fps`, `sample_rate`, and
`template` (V, 3). Any common audio file: WAV/FLAC/OGG through libsndfile, anything else through
ffmpeg; any sample rate and channel count (mixed down and resampled)."""
from __future__ import annotations

import argparse
import os
import sys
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
    """0 on success; 2, with one line on stderr naming the file, the defect and what to do, for
    any bad input (audio, model folder, output path): never a traceback."""
    import numpy as np

    from .audio_io import AudioError, read_audio
    from .manifest import Contract, ManifestError, read_manifest
    from .runtimes import OnnxRuntime
    from .stream import gaussian_noise, run_stream

    def fail(message: str) -> int:
        print(f"animate: {message}", file=sys.stderr)
        return 2

    out = Path(args.out)
    if out.suffix != ".npz":
        return fail(f"{out}: the output must be a .npz file")
    if args.ddim_steps is not None and args.ddim_steps < 1:
        return fail(f"--ddim-steps {args.ddim_steps}: give at least 1")
    if args.initial_noise_scale is not None and not 0 < args.initial_noise_scale <= 1:
        return fail(f"--initial-noise-scale {args.initial_noise_scale}: give a value in (0, 1]")
    try:
        # The audio is checked first (the manifest only gives its rate), then the model is loaded.
        model = Path(args.model)
        contract = Contract.from_manifest(read_manifest(model, verify=False), str(model / "manifest.json"))
        audio = read_audio(args.audio, contract.sample_rate)
        runtime = OnnxRuntime(model, threads=args.threads)
    except (AudioError, ManifestError) as exc:
        return fail(str(exc))
    result = run_stream(runtime, audio, ddim_steps=args.ddim_steps, noise=gaussian_noise(args.seed),
                        initial_noise_scale=args.initial_noise_scale)
    if result.clamped_actions:
        print(f"warning: {result.clamped_actions} actions were outside the inverse's domain and were clamped")
    tmp = out.with_name(out.stem + ".tmp.npz")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(tmp, vertices=result.frames, fps=np.float32(runtime.contract.fps),
                            sample_rate=np.int32(runtime.contract.sample_rate), template=runtime.template)
        os.replace(tmp, out)
    except OSError as exc:
        return fail(f"{out}: cannot write the output ({exc.strerror}); choose another path")
    print(f"{out}: {len(result.frames)} frames at {runtime.contract.fps:g} fps ({len(audio) / runtime.contract.sample_rate:.2f} s of audio)")
    return 0
