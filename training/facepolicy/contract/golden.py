"""The golden vectors of a model folder (docs/model-contract.md §7): one call of each graph
(PyTorch outputs) and a multi-step streaming run through the exported ONNX graphs with every
noise tensor stored, so the browser can check itself bit for bit."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .graphs import graph_specs
from .runtimes import OnnxRuntime, TorchRuntime, read_pose, read_weights
from .stream import run_stream
from .windows import audio_window_start

GOLDEN_STREAM_SECONDS = 0.75  # 23 frames: x^0 plus 3 policy steps of 8 frames (the last one cut)
# What each policy step of the golden run stores (its emitted frames are slices of stream/frames).
STEP_TENSORS = ("audio_window", "audio_features", "states", "observation", "noise", "actions")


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


def write_golden(model, folder: Path, seed: int, audio: np.ndarray | None, closure=None, articulation=None) -> dict:
    """Writes <folder>/golden/ (module docstring); returns the manifest's `golden` block. With
    `closure` (a ClosureRange; the pose file already in `folder`), the closure graph has a case
    and the stream runs guided; with `articulation` (the weights file already in `folder`), the
    stream's frames are gained."""
    from .articulation import WEIGHTS_FILE
    from .closure import GRAPH as CLOSURE_GRAPH, POSE_FILE
    cfg = model.cfg
    rng = np.random.default_rng(seed)
    g = GoldenWriter(folder / "golden")
    clip = audio if audio is not None else synthetic_speechlike(cfg, GOLDEN_STREAM_SECONDS, seed)

    # Single calls of the PyTorch model.
    window = np.zeros(cfg.audio_window, np.float32)
    window[: min(len(clip), cfg.audio_window)] = clip[: cfg.audio_window]
    tmpl = model.template.numpy()
    states = (tmpl[None] + rng.standard_normal((cfg.n_obs, cfg.vertex_count, 3)).astype(np.float32) * 0.002).astype(np.float32)
    noisy = rng.standard_normal((cfg.horizon, cfg.action_channels)).astype(np.float32)
    timestep = np.array([cfg.train_timesteps // 2], np.int64)
    pose = read_pose(folder / POSE_FILE, cfg.vertex_count) if closure is not None else None
    weights = read_weights(folder / WEIGHTS_FILE, cfg.vertex_count) if articulation is not None else None
    torch_rt = TorchRuntime(model, closure, pose, articulation, weights)
    feats = torch_rt.encode_audio(window)[None]
    obs = torch_rt.observe(states, feats[0])[None]
    eps = torch_rt.predict_noise(noisy, int(timestep[0]), obs[0])[None]
    calls = {"audio_encoder": ({"audio": window[None]}, {"audio_features": feats}),
             "perception": ({"states": states[None], "audio_features": feats}, {"observation": obs}),
             "denoiser": ({"noisy_actions": noisy[None], "timestep": timestep, "observation": obs}, {"noise": eps})}
    if closure is not None:
        calls[CLOSURE_GRAPH] = ({"audio_features": feats}, {"closure": torch_rt.closure(feats[0])[None]})
    cases = {graph: {side: {k: g.add(f"{graph}/{k}", v) for k, v in tensors.items()}
                     for side, tensors in zip(("inputs", "outputs"), io)} for graph, io in calls.items()}

    # Streaming run through onnxruntime (what the browser reproduces), all noise fixed and stored.
    # Each step's emitted frames are not stored apart (the model folder has a size budget).
    runtime = OnnxRuntime(folder, 1, torch_rt.contract, tmpl,
                          {g: s["file"] for g, s in graph_specs(cfg, closure is not None).items()}, POSE_FILE,
                          WEIGHTS_FILE)
    noise_rng = np.random.default_rng(seed + 1)
    result = run_stream(runtime, clip, noise=lambda i, shape: noise_rng.standard_normal(shape, dtype=np.float32), record=True)
    steps = [{"c": s["c"], "audio_window_start": int(audio_window_start(cfg, s["c"])),
              **{k: g.add(f"stream/step{i}/{k}", s[k]) for k in STEP_TENSORS + ("closure",) if k in s}}
             for i, s in enumerate(result.steps)]
    stream = {"audio": g.add("stream/audio", clip), "n_frames": int(result.frames.shape[0]),
              "ddim_steps": cfg.ddim_steps, "noise_scale": cfg.initial_noise_scale, "steps": steps,
              "frames": g.add("stream/frames", result.frames), "clamped_actions": result.clamped_actions}
    g.finish({"cases": cases, "stream": stream, "tolerance": {"graphs": 1e-4, "stream_frames_m": 1e-5}})
    return {"file": "golden/index.json"}


def rerun_golden_stream(folder: Path, runtime, changed_graphs: tuple[str, ...] = ()) -> None:
    """Runs the folder's golden stream again through `runtime` (same audio, same stored noise,
    same K and noise scale) and rewrites its frames and step tensors, with the closure graph's
    case and each step's probabilities when the runtime is guided: for a folder whose loop
    changed after export (closure-probe, articulate). The cases of `changed_graphs` (graphs
    replaced or rounded after export: distill-encoder, quantize) get the outputs that the new
    graphs give for the same inputs; with no PyTorch model left, onnxruntime is their reference."""
    gdir = folder / "golden"
    index = json.loads((gdir / "index.json").read_text())

    def tensor(name):
        spec = index["tensors"][name]
        return np.fromfile(gdir / spec["file"], "<" + {"float32": "f4", "int64": "i8"}[spec["dtype"]]).reshape(spec["shape"])

    g = GoldenWriter(gdir)
    g.index = index
    for graph in changed_graphs:
        case = index["cases"][graph]
        session = runtime.sessions[graph]
        outputs = session.run(None, {k: tensor(v) for k, v in case["inputs"].items()})
        case["outputs"] = {o.name: g.add(f"{graph}/{o.name}", y) for o, y in zip(session.get_outputs(), outputs)}
    s = index["stream"]
    noises = [tensor(step["noise"]) for step in s["steps"]]
    result = run_stream(runtime, tensor(s["audio"]), ddim_steps=s["ddim_steps"], noise=lambda i, shape: noises[i],
                        record=True, initial_noise_scale=s.get("noise_scale"), n_frames=s["n_frames"])
    for i, (step, rec) in enumerate(zip(s["steps"], result.steps)):
        step.pop("frames", None)  # older exports stored each step's frames; they would be stale now
        for k in STEP_TENSORS + ("closure",):
            if k in rec:
                step[k] = g.add(f"stream/step{i}/{k}", rec[k])
    s["frames"] = g.add("stream/frames", result.frames)
    s["clamped_actions"] = result.clamped_actions
    if runtime.contract.closure is not None:
        feats = index["cases"]["audio_encoder"]["outputs"]["audio_features"]
        index["cases"]["closure"] = {"inputs": {"audio_features": feats},
                                     "outputs": {"closure": g.add("closure/closure", runtime.closure(tensor(feats)[0])[None])}}
    used = set(_names(index["cases"])) | set(_names(index["stream"]))
    for name in set(index["tensors"]) - used:  # e.g. per-step frames of older exports
        (gdir / index["tensors"].pop(name)["file"]).unlink(missing_ok=True)
    g.finish({})


def _names(block):
    """Every string inside a golden index block (the tensor names it refers to, among others)."""
    if isinstance(block, str):
        yield block
    elif isinstance(block, dict):
        for v in block.values():
            yield from _names(v)
    elif isinstance(block, list):
        for v in block:
            yield from _names(v)
