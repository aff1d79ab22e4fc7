"""An exported model folder: manifest.json + ONNX graphs + template + golden vectors. Loading
verifies every file's sha256 first and refuses a folder that does not match its manifest."""
from __future__ import annotations

import hashlib
import json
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
        import onnxruntime as ort

        self.folder = Path(folder)
        self.manifest = read_manifest(self.folder)
        self.cfg = ModelConfig.from_dict(self.manifest["config"])
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        self.sessions = {g: ort.InferenceSession(str(self.folder / self.manifest["graphs"][g]["file"]), opts,
                                                 providers=["CPUExecutionProvider"]) for g in GRAPHS}
        from ..template import load_template

        self.template = load_template(self.folder / self.manifest["template"]["file"]).neutral
        if self.template.shape != (self.cfg.n_vertices, 3):
            raise ManifestError(f"{self.folder}: template has {self.template.shape[0]} vertices, model expects {self.cfg.n_vertices}")

    def encode_audio(self, window: np.ndarray) -> np.ndarray:
        return self.sessions["audio_encoder"].run(None, {"audio": window[None].astype(np.float32)})[0][0]

    def observe(self, states: np.ndarray, features: np.ndarray) -> np.ndarray:
        return self.sessions["perception"].run(None, {"states": states[None].astype(np.float32),
                                                      "audio_features": features[None].astype(np.float32)})[0][0]

    def predict_noise(self, noisy: np.ndarray, t: int, obs: np.ndarray) -> np.ndarray:
        return self.sessions["denoiser"].run(None, {"noisy_actions": noisy[None].astype(np.float32),
                                                    "timestep": np.array([t], np.int64),
                                                    "observation": obs[None].astype(np.float32)})[0][0]
