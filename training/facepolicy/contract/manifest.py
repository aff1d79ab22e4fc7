"""manifest.json: written by the exporter, read here exactly as the browser reads it
(docs/model-contract.md §2). The `config` block is provenance only: nothing here reads it.

Schema 2 is written; schema 1 (models/default) is still read: its `scheduler.default_steps` is
the step count, and its look-ahead is computed from the windows."""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from . import windows as W
from .ddim import FINAL_ALPHAS_CUMPROD, alphas_cumprod, ddim_timesteps

SCHEMA_VERSION = 2
READABLE_VERSIONS = (1, 2)
GRAPHS = ("audio_encoder", "perception", "denoiser")
MAX_DDIM_STEPS_LISTED = 20


class ManifestError(ValueError):
    """A model folder is incomplete, altered or of an unknown schema."""


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True)
class Contract:
    """Every number a runtime needs: the windows, the action map and the DDIM schedule."""
    fps: float
    sample_rate: int
    vertex_count: int
    horizon: int
    n_obs: int
    n_act: int
    audio_left: int
    audio_right: int
    audio_window: int
    eps: float
    beta: float
    leak: float
    train_timesteps: int
    alphas_cumprod: np.ndarray  # float64 (T,)
    final_alphas_cumprod: float
    ddim_steps: int
    initial_noise_scale: float
    timesteps: dict[int, list[int]] = field(default_factory=dict)  # K -> [t_0 .. t_{K-1}] as listed
    # Python-only ablations of the report (never in a manifest: those models are not exportable).
    representation: str = "action"
    decoder: str = "diffusion"

    @property
    def action_channels(self) -> int:
        return 3 * self.vertex_count

    @property
    def lookahead_samples(self) -> int:
        return W.lookahead_samples(self)

    def timesteps_for(self, k: int) -> list[int]:
        """The listed timesteps for K steps; other K by the manifest's trailing rule."""
        return self.timesteps[k] if k in self.timesteps else ddim_timesteps(self.train_timesteps, k)

    @classmethod
    def from_manifest(cls, m: dict, where: str = "manifest") -> "Contract":
        win, act, sched = m["windows"], m["actions"], m["scheduler"]
        steps = sched["ddim_steps"] if m["schema_version"] >= 2 else sched["default_steps"]
        c = cls(fps=float(m["fps"]), sample_rate=int(m["sample_rate"]), vertex_count=int(m["vertex_count"]),
                **{k: int(win[k]) for k in ("horizon", "n_obs", "n_act", "audio_left", "audio_right", "audio_window")},
                eps=float(act["eps"]), beta=float(act["beta"]), leak=float(act["leak"]),
                train_timesteps=int(sched["train_timesteps"]),
                alphas_cumprod=np.asarray(sched["alphas_cumprod"], np.float64),
                final_alphas_cumprod=float(sched["final_alphas_cumprod"]), ddim_steps=int(steps),
                initial_noise_scale=float(sched.get("initial_noise_scale", 1.0)),
                timesteps={int(k): [int(t) for t in v] for k, v in sched.get("timesteps", {}).items()})
        if m["schema_version"] >= 2 and int(win["lookahead_samples"]) != c.lookahead_samples:
            raise ManifestError(f"{where}: windows.lookahead_samples is {win['lookahead_samples']}, but its windows "
                                f"give {c.lookahead_samples} (audio_window - audio_left - floor(n_obs * sample_rate / fps)); "
                                "the manifest is inconsistent: re-export the model")
        return c

    @classmethod
    def from_config(cls, cfg) -> "Contract":
        """The contract a model.config.ModelConfig exports to (for the PyTorch runtime)."""
        same = {f.name: getattr(cfg, f.name) for f in fields(cls) if hasattr(cfg, f.name)}  # the config's names are ours
        return cls(**same, alphas_cumprod=alphas_cumprod(cfg.train_timesteps), final_alphas_cumprod=FINAL_ALPHAS_CUMPROD)


def read_manifest(folder: str | Path, verify: bool = True) -> dict:
    """manifest.json of a model folder, its schema checked and (verify) every file's sha256."""
    folder = Path(folder)
    path = folder / "manifest.json"
    if not path.is_file():
        raise ManifestError(f"{path}: missing; export a model with `facepolicy export`")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ManifestError(f"{path}: not valid JSON ({exc})") from exc
    if manifest.get("schema_version") not in READABLE_VERSIONS:
        raise ManifestError(f"{path}: schema_version {manifest.get('schema_version')!r}, this code reads "
                            f"{' and '.join(map(str, READABLE_VERSIONS))}")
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
    Contract.from_manifest(manifest, str(path))  # refuses an inconsistent one
    return manifest


def build_manifest(cfg, graphs: dict, template, folder: Path, trained: bool, golden: dict, training: dict | None,
                   opset: int) -> dict:
    """The schema-2 manifest of an export of a model with config `cfg` into `folder` (every file
    but the manifest already written there)."""
    c = Contract.from_config(cfg)
    manifest = {
        "schema_version": SCHEMA_VERSION,
        "name": folder.name.split(".tmp")[0],
        "trained": trained,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "fps": c.fps,
        "sample_rate": c.sample_rate,
        "vertex_count": c.vertex_count,
        "windows": {
            "horizon": c.horizon, "n_obs": c.n_obs, "n_act": c.n_act,
            "first_horizon_frame": "c - (n_obs - 1)",
            "observed_states": "x^{c-n_obs+1} .. x^c",
            "executed_slice": [c.n_obs - 1, c.n_obs - 1 + c.n_act],
            "emitted_frames": "x^{c+1} .. x^{c+n_act}",
            "initial_history": "n_obs copies of the template; x^0 = template",
            "audio_left": c.audio_left, "audio_right": c.audio_right, "audio_window": c.audio_window,
            "audio_window_start": "floor((c - (n_obs - 1)) * sample_rate / fps + 0.5) - audio_left",
            "samples_needed": "audio_window_start + audio_window",
            "lookahead_samples": c.lookahead_samples,
            "outside_input": "zeros",
            "frame_count": "ceil(samples * fps / sample_rate)",
        },
        "actions": {
            "eps": c.eps, "beta": c.beta, "leak": c.leak,
            "norm": "Frobenius over all vertex_count x 3 values of one frame",
            "max_scaled_norm": float(np.exp(-0.5) / np.sqrt(2 * c.beta)),
            "accumulate": "x' = template + (1 - leak) (x - template) + G(a)",
        },
        "scheduler": {
            "type": "ddim", "eta": 0.0, "prediction": "epsilon",
            "train_timesteps": c.train_timesteps, "beta_schedule": "squaredcos_cap_v2",
            "alphas_cumprod": [float(v) for v in c.alphas_cumprod],
            "final_alphas_cumprod": c.final_alphas_cumprod,
            "timestep_spacing": "trailing: t_i = floor(T - i*T/K + 0.5) - 1, i = 0..K-1",
            "ddim_steps": c.ddim_steps,
            "initial_noise_scale": c.initial_noise_scale,
            "timesteps": {str(k): ddim_timesteps(c.train_timesteps, k) for k in range(1, MAX_DDIM_STEPS_LISTED + 1)},
        },
        "graphs": graphs,
        "opset": opset,
        "template": {"file": "template.glb", "mesh": "head", "sha256": sha256_file(folder / "template.glb")},
        "regions": {"lip": [int(i) for i in template.lip], "upper_face": [int(i) for i in template.upper_face]},
        "golden": golden,
        "config": cfg.to_dict(),  # provenance: the training-side config, read by no runtime
    }
    if training is not None:
        manifest["training"] = training
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != "manifest.json")
    manifest["files"] = {str(p.relative_to(folder)): sha256_file(p) for p in files}
    return manifest
