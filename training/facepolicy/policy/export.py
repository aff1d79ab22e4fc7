"""`facepolicy export`: a checkpoint -> an ONNX model folder (the contract with the browser).

    models/<name>/manifest.json          everything the runtime needs, sha256 of every file
    models/<name>/audio_encoder.onnx     audio (B, W) -> audio_features (B, H, A)
    models/<name>/perception.onnx        states (B, N_obs, V, 3), audio_features -> observation (B, H, O)
    models/<name>/denoiser.onnx          noisy_actions (B, H, 3V), timestep (B,), observation -> noise (B, H, 3V)
    models/<name>/template.glb, regions.json, NOTICE   the head the vertices belong to
    models/<name>/golden/                inputs, fixed noise and expected outputs (index.json + float32 .bin)

The folder is written under a temporary name and renamed into place, so a failed export never
leaves a half-written model behind."""
from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

OPSET = 17
GOLDEN_STREAM_SECONDS = 0.75  # 23 frames: x^0 plus 3 policy steps of 8 frames (the last one cut)
MAX_DDIM_STEPS_LISTED = 20


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", nargs="?", help="training checkpoint (.pt); omit with --init")
    p.add_argument("--init", action="store_true", help="export a freshly initialised (untrained) model")
    p.add_argument("--template", default=None,
                   help="template folder (template.glb, regions.json; default: the shipped head, models/default)")
    p.add_argument("--out", required=True, help="model folder to write, e.g. models/default")
    p.add_argument("--steps", type=int, default=None, help="default DDIM step count written to the manifest")
    p.add_argument("--noise-scale", type=float, default=None,
                   help="standard deviation of DDIM's starting sample written to the manifest (default 1)")
    p.add_argument("--golden-audio", default=None, help="audio file for the golden streaming run (default: synthetic)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--training-info", default=None, help="JSON file with training details to embed in the manifest")


def run(args) -> int:
    import torch

    from ..template import SHIPPED_TEMPLATE, load_template
    from .checkpoint import load_model
    from .config import ModelConfig
    from .model import FacePolicy

    torch.manual_seed(args.seed)
    template = load_template(args.template or SHIPPED_TEMPLATE)
    if args.init:
        cfg = ModelConfig(n_vertices=len(template.neutral))
        model = FacePolicy(cfg, template.neutral).eval()
        # A fresh U-Net predicts exactly no motion (zero output layer); small random output
        # weights make the golden vectors of an untrained model exercise the whole loop.
        with torch.no_grad():
            model.denoiser.out_proj.weight.normal_(0, 0.02)
        trained = False
    elif args.checkpoint:
        model = load_model(args.checkpoint)
        if not model.cfg.exportable:
            raise SystemExit(f"{args.checkpoint}: an ablation model (representation {model.cfg.representation!r}, "
                             f"decoder {model.cfg.decoder!r}) that the model contract cannot describe; only "
                             "representation 'action' with decoder 'diffusion' exports (evaluate it with `facepolicy eval`)")
        trained = True
    else:
        raise SystemExit("export: give a checkpoint, or --init for an untrained model")
    from dataclasses import replace

    if args.steps is not None:
        model.cfg = replace(model.cfg, inference_steps=args.steps)
    if args.noise_scale is not None:
        model.cfg = replace(model.cfg, noise_scale=args.noise_scale)
    golden_audio = None
    if args.golden_audio:
        from .audio_io import read_audio

        golden_audio = read_audio(args.golden_audio, model.cfg.sample_rate)[: int(GOLDEN_STREAM_SECONDS * model.cfg.sample_rate)]
    info = json.loads(Path(args.training_info).read_text()) if args.training_info else None
    out = export_model(model, template, args.out, trained=trained, golden_audio=golden_audio,
                       seed=args.seed, training=info)
    print(f"exported {out}")
    return 0


# ------------------------------------------------------------------------------------------------

def _graph_modules(model):
    import torch.nn as nn

    class AudioGraph(nn.Module):
        def __init__(self):
            super().__init__()
            self.m = model

        def forward(self, audio):
            return self.m.encode_audio(audio)

    class PerceptionGraph(nn.Module):
        def __init__(self):
            super().__init__()
            self.m = model

        def forward(self, states, audio_features):
            return self.m.observe(states, audio_features)

    class DenoiserGraph(nn.Module):
        def __init__(self):
            super().__init__()
            self.m = model

        def forward(self, noisy_actions, timestep, observation):
            return self.m.predict_noise(noisy_actions, timestep, observation)

    return AudioGraph().eval(), PerceptionGraph().eval(), DenoiserGraph().eval()


def graph_specs(cfg) -> dict:
    """Tensor names, shapes ('batch' = dynamic) and dtypes of the three graphs."""
    f32, i64 = "float32", "int64"
    return {
        "audio_encoder": {
            "file": "audio_encoder.onnx",
            "inputs": [{"name": "audio", "shape": ["batch", cfg.audio_window], "dtype": f32}],
            "outputs": [{"name": "audio_features", "shape": ["batch", cfg.horizon, cfg.audio_dim], "dtype": f32}],
        },
        "perception": {
            "file": "perception.onnx",
            "inputs": [{"name": "states", "shape": ["batch", cfg.n_obs, cfg.n_vertices, 3], "dtype": f32},
                       {"name": "audio_features", "shape": ["batch", cfg.horizon, cfg.audio_dim], "dtype": f32}],
            "outputs": [{"name": "observation", "shape": ["batch", cfg.horizon, cfg.obs_dim], "dtype": f32}],
        },
        "denoiser": {
            "file": "denoiser.onnx",
            "inputs": [{"name": "noisy_actions", "shape": ["batch", cfg.horizon, cfg.action_channels], "dtype": f32},
                       {"name": "timestep", "shape": ["batch"], "dtype": i64},
                       {"name": "observation", "shape": ["batch", cfg.horizon, cfg.obs_dim], "dtype": f32}],
            "outputs": [{"name": "noise", "shape": ["batch", cfg.horizon, cfg.action_channels], "dtype": f32}],
        },
    }


def export_graphs(model, folder: Path, int8_audio: bool = False) -> None:
    """Writes the three graphs; their large weights are stored as float16 (see half_weights),
    which requires the model's parameters to be rounded to float16 already (export_model does),
    and with `int8_audio` the audio encoder's int8-grid weights as int8 (see int8_weights)."""
    import torch

    from .half_weights import store_initializers_as_half
    from .int8_weights import int8_weights, store_initializers_as_int8

    cfg = model.cfg
    audio_g, perc_g, den_g = _graph_modules(model)
    specs = graph_specs(cfg)
    b = 2  # a batch of 2 keeps the exporter from baking a batch of 1 into the GRU
    examples = {
        "audio_encoder": (audio_g, (torch.randn(b, cfg.audio_window) * 0.1,)),
        "perception": (perc_g, (model.template.expand(b, cfg.n_obs, -1, -1).contiguous(), torch.randn(b, cfg.horizon, cfg.audio_dim))),
        "denoiser": (den_g, (torch.randn(b, cfg.horizon, cfg.action_channels), torch.tensor([cfg.train_timesteps - 1, 1]), torch.randn(b, cfg.horizon, cfg.obs_dim))),
    }
    for name, (module, inputs) in examples.items():
        spec = specs[name]
        names_in = [t["name"] for t in spec["inputs"]]
        names_out = [t["name"] for t in spec["outputs"]]
        dyn = {n: {0: "batch"} for n in names_in + names_out}
        with torch.no_grad():
            torch.onnx.export(module, inputs, str(folder / spec["file"]), dynamo=False, opset_version=OPSET,
                              input_names=names_in, output_names=names_out, dynamic_axes=dyn, do_constant_folding=True)
        if int8_audio and name == "audio_encoder":
            expected = len(int8_weights(model.audio_encoder.whisper))
            found = store_initializers_as_int8(folder / spec["file"])
            if found != expected:  # a weight off its grid would otherwise ship in float32, silently
                raise ValueError(f"{spec['file']}: {found} of Whisper's {expected} weight matrices lie on an int8 grid; "
                                 "was the model built with whisper_int8 and its checkpoint's weights left as trained?")
        store_initializers_as_half(folder / spec["file"])


def synthetic_speechlike(cfg, seconds: float, seed: int) -> np.ndarray:
    """A deterministic voiced signal with syllable-rate loudness changes and a silent gap: no
    speech engine needed to rebuild the golden vectors."""
    rng = np.random.default_rng(seed)
    n = int(seconds * cfg.sample_rate)
    t = np.arange(n) / cfg.sample_rate
    f0 = 120 + 20 * np.sin(2 * np.pi * 1.5 * t)
    phase = 2 * np.pi * np.cumsum(f0) / cfg.sample_rate
    voice = sum(np.sin(k * phase) / k for k in range(1, 12))
    envelope = np.clip(np.sin(2 * np.pi * 4.0 * t), 0, None) * (t > 0.1)
    x = 0.3 * voice * envelope + 0.01 * rng.standard_normal(n)
    return (x / np.max(np.abs(x)) * 0.5).astype(np.float32)


class GoldenWriter:
    """index.json maps a tensor name to {file, dtype, shape}; data is little-endian, C order."""

    def __init__(self, folder: Path):
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        self.index: dict = {"format": "little-endian raw arrays, C order", "tensors": {}}

    def add(self, name: str, array: np.ndarray) -> str:
        a = np.ascontiguousarray(array)
        dtype = {np.dtype(np.float32): "float32", np.dtype(np.int64): "int64"}[a.dtype]
        file = name.replace("/", "_") + ".bin"
        (self.folder / file).write_bytes(a.astype(a.dtype.newbyteorder("<")).tobytes())
        self.index["tensors"][name] = {"file": file, "dtype": dtype, "shape": list(a.shape)}
        return name

    def finish(self, extra: dict) -> None:
        self.index.update(extra)
        (self.folder / "index.json").write_text(json.dumps(self.index, indent=1) + "\n")


def write_golden(model, folder: Path, seed: int, audio: np.ndarray | None) -> dict:
    """Per-graph single calls (PyTorch outputs) and a multi-step streaming run through the
    exported ONNX graphs with every noise tensor stored."""
    import torch

    from .package import OnnxRuntime
    from .stream import run_stream
    from .windows import audio_window_start

    cfg = model.cfg
    rng = np.random.default_rng(seed)
    g = GoldenWriter(folder / "golden")
    clip = audio if audio is not None else synthetic_speechlike(cfg, GOLDEN_STREAM_SECONDS, seed)

    # Single calls.
    window = np.zeros(cfg.audio_window, np.float32)
    window[: min(len(clip), cfg.audio_window)] = clip[: cfg.audio_window]
    tmpl = model.template.numpy()
    states = (tmpl[None] + rng.standard_normal((cfg.n_obs, cfg.n_vertices, 3)).astype(np.float32) * 0.002).astype(np.float32)
    noisy = rng.standard_normal((cfg.horizon, cfg.action_channels)).astype(np.float32)
    timestep = np.array([cfg.train_timesteps // 2], np.int64)
    with torch.no_grad():
        feats = model.encode_audio(torch.from_numpy(window[None])).numpy()
        obs = model.observe(torch.from_numpy(states[None]), torch.from_numpy(feats)).numpy()
        eps = model.predict_noise(torch.from_numpy(noisy[None]), torch.from_numpy(timestep), torch.from_numpy(obs)).numpy()
    cases = {
        "audio_encoder": {"inputs": {"audio": g.add("audio_encoder/audio", window[None])},
                          "outputs": {"audio_features": g.add("audio_encoder/audio_features", feats)}},
        "perception": {"inputs": {"states": g.add("perception/states", states[None]),
                                  "audio_features": g.add("perception/audio_features", feats)},
                       "outputs": {"observation": g.add("perception/observation", obs)}},
        "denoiser": {"inputs": {"noisy_actions": g.add("denoiser/noisy_actions", noisy[None]),
                                "timestep": g.add("denoiser/timestep", timestep),
                                "observation": g.add("denoiser/observation", obs)},
                     "outputs": {"noise": g.add("denoiser/noise", eps)}},
    }

    # Streaming run through onnxruntime (what the browser reproduces), all noise fixed and stored.
    # Each step's emitted frames are not stored apart: they are slices of stream/frames, and the
    # model folder has a size budget.
    runtime = OnnxRuntime.from_graphs(folder, cfg, tmpl, {g: s["file"] for g, s in graph_specs(cfg).items()})
    noise_rng = np.random.default_rng(seed + 1)
    result = run_stream(runtime, clip, noise=lambda i, shape: noise_rng.standard_normal(shape, dtype=np.float32), record=True)
    steps = []
    for i, s in enumerate(result.steps):
        steps.append({
            "c": s["c"],
            "audio_window_start": int(audio_window_start(cfg, s["c"])),
            "audio_window": g.add(f"stream/step{i}/audio_window", s["audio_window"]),
            "audio_features": g.add(f"stream/step{i}/audio_features", s["audio_features"]),
            "states": g.add(f"stream/step{i}/states", s["states"]),
            "observation": g.add(f"stream/step{i}/observation", s["observation"]),
            "noise": g.add(f"stream/step{i}/noise", s["noise"]),
            "actions": g.add(f"stream/step{i}/actions", s["actions"]),
        })
    stream = {"audio": g.add("stream/audio", clip), "n_frames": int(result.frames.shape[0]),
              "ddim_steps": cfg.inference_steps, "noise_scale": cfg.noise_scale, "steps": steps, "frames": g.add("stream/frames", result.frames),
              "clamped_actions": result.clamped_actions}
    g.finish({"cases": cases, "stream": stream,
              "tolerance": {"graphs": 1e-4, "stream_frames_m": 1e-5}})
    return {"file": "golden/index.json"}


def build_manifest(model, template, folder: Path, trained: bool, golden: dict, training: dict | None) -> dict:
    from .diffusion import alphas_cumprod, ddim_timesteps
    from .package import SCHEMA_VERSION, sha256_file

    cfg = model.cfg
    acp = alphas_cumprod(cfg.train_timesteps)
    manifest = {
        "schema_version": SCHEMA_VERSION,
        "name": folder.name.split(".tmp")[0],
        "trained": trained,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "fps": cfg.fps,
        "sample_rate": cfg.sample_rate,
        "vertex_count": cfg.n_vertices,
        "windows": {
            "horizon": cfg.horizon, "n_obs": cfg.n_obs, "n_act": cfg.n_act,
            "first_horizon_frame": "c - (n_obs - 1)",
            "observed_states": "x^{c-n_obs+1} .. x^c",
            "executed_slice": [cfg.n_obs - 1, cfg.n_obs - 1 + cfg.n_act],
            "emitted_frames": "x^{c+1} .. x^{c+n_act}",
            "initial_history": "n_obs copies of the template; x^0 = template",
            "audio_left": cfg.audio_left, "audio_right": cfg.audio_right, "audio_window": cfg.audio_window,
            "audio_window_start": "floor((c - (n_obs - 1)) * sample_rate / fps + 0.5) - audio_left",
            "samples_needed": "audio_window_start + audio_window",
            "outside_input": "zeros",
            "frame_count": "ceil(samples * fps / sample_rate)",
        },
        "actions": {
            "eps": cfg.eps, "beta": cfg.beta, "leak": cfg.leak,
            "norm": "Frobenius over all vertex_count x 3 values of one frame",
            "max_scaled_norm": float(np.exp(-0.5) / np.sqrt(2 * cfg.beta)),
            "accumulate": "x' = template + (1 - leak) (x - template) + G(a)",
        },
        "scheduler": {
            "type": "ddim", "eta": 0.0, "prediction": "epsilon",
            "train_timesteps": cfg.train_timesteps, "beta_schedule": "squaredcos_cap_v2",
            "alphas_cumprod": [float(v) for v in acp],
            "final_alphas_cumprod": 1.0,
            "timestep_spacing": "trailing: t_i = floor(T - i*T/K + 0.5) - 1, i = 0..K-1",
            "default_steps": cfg.inference_steps,
            "initial_noise_scale": cfg.noise_scale,
            "timesteps": {str(k): ddim_timesteps(cfg.train_timesteps, k) for k in range(1, MAX_DDIM_STEPS_LISTED + 1)},
        },
        "graphs": graph_specs(cfg),
        "opset": OPSET,
        "template": {"file": "template.glb", "mesh": "head", "sha256": sha256_file(folder / "template.glb")},
        "regions": {"lip": [int(i) for i in template.lip], "upper_face": [int(i) for i in template.upper_face]},
        "golden": golden,
        "config": cfg.to_dict(),
    }
    if training is not None:
        manifest["training"] = training
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != "manifest.json")
    manifest["files"] = {str(p.relative_to(folder)): sha256_file(p) for p in files}
    return manifest


def export_model(model, template, out: str | Path, trained: bool, golden_audio: np.ndarray | None = None,
                 seed: int = 0, training: dict | None = None) -> Path:
    """Exports `model` (whose large parameters are rounded to float16 in place, except a Whisper
    encoder's that it was trained with on an int8 grid, `whisper_int8`) to the folder `out`."""
    from .half_weights import round_parameters_to_half

    out = Path(out)
    if not np.allclose(model.template.numpy(), template.neutral, atol=1e-7):
        raise ValueError(f"{template.path}: this template's neutral mesh is not the one the model was trained on")
    tmp = out.with_name(out.name + ".tmp-export")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        for name in ("template.glb", "regions.json", "NOTICE"):
            if (Path(template.path) / name).is_file():
                shutil.copyfile(Path(template.path) / name, tmp / name)
        if model.cfg.audio_encoder == "whisper":  # its weights come with their own licence notice
            from .whisper import NOTICE

            notice = tmp / "NOTICE"
            # Re-exporting into models/default copies a NOTICE that already carries it.
            if NOTICE.strip() not in (notice.read_text() if notice.is_file() else ""):
                with open(notice, "a") as f:
                    f.write(NOTICE)
        # Keep hand-written docs that live beside an existing export (TRAINING.md, config.json).
        for keep in ("TRAINING.md", "config.json", "README.md"):
            if (out / keep).is_file():
                shutil.copyfile(out / keep, tmp / keep)
        # Rounded once here, so the ONNX files, the golden vectors (PyTorch outputs) and the
        # streaming run all describe the same float16-representable weights.
        int8_audio = model.cfg.audio_encoder == "whisper" and model.cfg.whisper_int8
        # The int8-grid weights stay as trained: float16 rounding would move them off the grid.
        round_parameters_to_half(model, keep=model.audio_encoder.whisper if int8_audio else None)
        export_graphs(model, tmp, int8_audio)
        golden = write_golden(model, tmp, seed, golden_audio)
        manifest = build_manifest(model, template, tmp, trained, golden, training)
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
        if out.exists():
            old = out.with_name(out.name + ".old-export")
            if old.exists():
                shutil.rmtree(old)
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
