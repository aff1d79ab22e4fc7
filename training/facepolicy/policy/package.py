"""An exported model folder: manifest.json + ONNX graphs + template + golden vectors. Loading
verifies every file's sha256 first and refuses a folder that does not match its manifest."""
from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from .config import ModelConfig

SCHEMA_VERSION = 1
GRAPHS = ("audio_encoder", "perception", "denoiser")


class ManifestError(ValueError):
    """A model folder is incomplete, altered or of an unknown schema."""


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_manifest(folder: str | Path, verify: bool = True) -> dict:
    folder = Path(folder)
    path = folder / "manifest.json"
    if not path.is_file():
        raise ManifestError(f"{path}: missing; export a model with `facepolicy export`")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ManifestError(f"{path}: not valid JSON ({exc})") from exc
    if manifest.get("schema_version") != SCHEMA_VERSION:
        raise ManifestError(f"{path}: schema_version {manifest.get('schema_version')!r}, this code reads {SCHEMA_VERSION}")
    if verify:
        for name, expected in manifest.get("files", {}).items():
            f = folder / name
            if not f.is_file():
                raise ManifestError(f"{path}: lists {name}, which is missing from {folder}")
            actual = sha256_file(f)
            if actual != expected:
                raise ManifestError(f"{f}: sha256 {actual[:16]}... does not match the manifest's {expected[:16]}...; "
                                    "the folder was altered after export: re-export it")
        for g in GRAPHS:
            if manifest["graphs"][g]["file"] not in manifest.get("files", {}):
                raise ManifestError(f"{path}: graph file of {g} is not covered by the manifest's hashes")
    return manifest


class OnnxRuntime:
    """The three ONNX graphs behind the streaming-loop runtime interface (onnxruntime, CPU)."""

    def __init__(self, folder: str | Path, threads: int = 2):
        from ..template import load_template

        folder = Path(folder)
        manifest = read_manifest(folder)
        # The sampling settings the browser reads (scheduler) win over the training config's copy.
        sched = manifest["scheduler"]
        cfg = replace(ModelConfig.from_dict(manifest["config"]), inference_steps=sched["default_steps"],
                      noise_scale=sched.get("initial_noise_scale", 1.0))
        template = load_template(folder / manifest["template"]["file"]).neutral
        if template.shape != (cfg.n_vertices, 3):
            raise ManifestError(f"{folder}: template has {template.shape[0]} vertices, model expects {cfg.n_vertices}")
        self._open(folder, cfg, template, {g: manifest["graphs"][g]["file"] for g in GRAPHS}, threads)
        self.manifest = manifest

    @classmethod
    def from_graphs(cls, folder: str | Path, cfg: ModelConfig, template: np.ndarray, files: dict[str, str],
                    threads: int = 1) -> "OnnxRuntime":
        """Graphs that have no manifest yet (while an export writes its golden vectors)."""
        rt = cls.__new__(cls)
        rt._open(Path(folder), cfg, template, files, threads)
        rt.manifest = None
        return rt

    def _open(self, folder: Path, cfg: ModelConfig, template: np.ndarray, files: dict[str, str], threads: int) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        self.folder, self.cfg, self.template = folder, cfg, np.asarray(template, np.float32)
        self.sessions = {g: ort.InferenceSession(str(folder / files[g]), opts, providers=["CPUExecutionProvider"])
                         for g in GRAPHS}

    def encode_audio(self, window: np.ndarray) -> np.ndarray:
        return self.sessions["audio_encoder"].run(None, {"audio": window[None].astype(np.float32)})[0][0]

    def observe(self, states: np.ndarray, features: np.ndarray) -> np.ndarray:
        return self.sessions["perception"].run(None, {"states": states[None].astype(np.float32),
                                                      "audio_features": features[None].astype(np.float32)})[0][0]

    def predict_noise(self, noisy: np.ndarray, t: int, obs: np.ndarray) -> np.ndarray:
        return self.sessions["denoiser"].run(None, {"noisy_actions": noisy[None].astype(np.float32),
                                                    "timestep": np.array([t], np.int64),
                                                    "observation": obs[None].astype(np.float32)})[0][0]
