"""manifest.json: written by the exporter, read here exactly as the browser reads it
(docs/model-contract.md §2). The `config` block is provenance only: nothing here reads it.

Schema 4 is written; schemas 1 to 3 are still read: schema 1's `scheduler.default_steps` is
the step count, and its look-ahead is computed from the windows. Schema 3 added the optional
closure guidance (closure.py), schema 4 the optional articulation gain (articulation.py)."""
from __future__ import annotations

import hashlib
import json
import math
import re
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from . import windows as W
from .articulation import Articulation
from .closure import GRAPH as CLOSURE_GRAPH, ClosureRange
from .ddim import FINAL_ALPHAS_CUMPROD, alphas_cumprod, ddim_timesteps

SCHEMA_VERSION = 4
READABLE_VERSIONS = (1, 2, 3, 4)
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
    closure: ClosureRange | None = None  # closure guidance (schema 3), when the model has it
    articulation: Articulation | None = None  # articulation gain (schema 4), when the model has it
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
        """The contract of a parsed manifest; a missing field, a wrong type or an impossible value
        is a ManifestError naming `where` and the field."""
        f = _Fields(m, where)
        version = f.get("schema_version", int)
        # Upper bounds far above any model keep a hostile manifest from sizing huge buffers.
        train_timesteps = f.get("scheduler.train_timesteps", int, minimum=1, maximum=100_000)
        steps = f.get("scheduler.ddim_steps" if version >= 2 else "scheduler.default_steps", int, minimum=1,
                      maximum=train_timesteps)
        fps = f.get("fps", float, positive=True, maximum=1000.0)
        sample_rate = f.get("sample_rate", int, minimum=1, maximum=384_000)
        alphas = f.get("scheduler.alphas_cumprod", list)
        if not isinstance(alphas, list) or len(alphas) != train_timesteps:
            raise ManifestError(f"{where}: field scheduler.alphas_cumprod has {len(alphas)} values, but "
                                f"scheduler.train_timesteps is {train_timesteps}; re-export the model")
        for i in range(len(alphas)):
            a = f.get(f"scheduler.alphas_cumprod.{i}", float)
            if not 0.0 < a <= 1.0:
                raise ManifestError(f"{where}: field scheduler.alphas_cumprod.{i} is {a!r}, expected a value in (0, 1]")
        listed = f.get("scheduler.timesteps", dict, optional=True) or {}
        timesteps = {}
        for k in listed:
            if not (isinstance(k, str) and k.isdigit() and int(k) >= 1):
                raise ManifestError(f"{where}: field scheduler.timesteps has the key {k!r}, expected a step count >= 1")
            ts = f.get(f"scheduler.timesteps.{k}", list)
            timesteps[int(k)] = [f.get(f"scheduler.timesteps.{k}.{i}", int, minimum=0, maximum=train_timesteps - 1)
                                 for i in range(len(ts))]
        noise_scale = f.get("scheduler.initial_noise_scale", float, optional=True)
        most_samples = 60 * sample_rate  # a window of a minute
        c = cls(fps=fps, sample_rate=sample_rate, vertex_count=f.get("vertex_count", int, minimum=1, maximum=1_000_000),
                **{k: f.get(f"windows.{k}", int, minimum=1, maximum=4096) for k in ("horizon", "n_obs", "n_act")},
                audio_window=f.get("windows.audio_window", int, minimum=1, maximum=most_samples),
                **{k: f.get(f"windows.{k}", int, minimum=0, maximum=most_samples) for k in ("audio_left", "audio_right")},
                eps=f.get("actions.eps", float, positive=True), beta=f.get("actions.beta", float, positive=True),
                leak=f.get("actions.leak", float, minimum=0.0, maximum=1.0),
                train_timesteps=train_timesteps, alphas_cumprod=np.asarray(alphas, np.float64),
                final_alphas_cumprod=f.get("scheduler.final_alphas_cumprod", float, positive=True), ddim_steps=steps,
                initial_noise_scale=1.0 if noise_scale is None else noise_scale, timesteps=timesteps)
        if c.n_obs < 1 or c.n_act < 1 or c.n_obs - 1 + c.n_act > c.horizon:
            raise ManifestError(f"{where}: fields windows.n_obs ({c.n_obs}) and windows.n_act ({c.n_act}) do not fit "
                                f"windows.horizon ({c.horizon}); re-export the model")
        if version >= 3 and f.get("closure", dict, optional=True) is not None:
            c = replace(c, closure=_closure_range(f, c, where))
        elif version >= 3 and f.get(f"graphs.{CLOSURE_GRAPH}", dict, optional=True) is not None:
            raise ManifestError(f"{where}: graphs.{CLOSURE_GRAPH} is there but the closure block is not; a closure "
                                "detector without its guidance settings: re-export the model")
        if version >= 4 and f.get("articulation", dict, optional=True) is not None:
            c = replace(c, articulation=_articulation(f, c, where))
        if version >= 2:
            lookahead = f.get("windows.lookahead_samples", int)
            if lookahead != c.lookahead_samples:
                raise ManifestError(f"{where}: windows.lookahead_samples is {lookahead}, but its windows "
                                    f"give {c.lookahead_samples} (audio_window - audio_left - floor(n_obs * sample_rate / fps)); "
                                    "the manifest is inconsistent: re-export the model")
        return c

    @classmethod
    def from_config(cls, cfg) -> "Contract":
        """The contract a model.config.ModelConfig exports to (for the PyTorch runtime)."""
        same = {f.name: getattr(cfg, f.name) for f in fields(cls) if hasattr(cfg, f.name)}  # the config's names are ours
        return cls(**same, alphas_cumprod=alphas_cumprod(cfg.train_timesteps), final_alphas_cumprod=FINAL_ALPHAS_CUMPROD)


def _closure_range(f: "_Fields", c: Contract, where: str) -> ClosureRange:
    """The closure block's guidance range, its graph and pose checked against the model's shapes."""
    if f.get("closure.graph", str) != CLOSURE_GRAPH:
        raise ManifestError(f"{where}: field closure.graph is {f.m['closure']['graph']!r}, expected {CLOSURE_GRAPH!r}")
    f.get(f"graphs.{CLOSURE_GRAPH}.file", str)
    shape = [f.get(f"closure.pose.shape.{i}", int) for i in range(2)]
    if shape != [c.vertex_count, 4] or len(f.m["closure"]["pose"]["shape"]) != 2:
        raise ManifestError(f"{where}: field closure.pose.shape is {f.m['closure']['pose']['shape']!r}, expected "
                            f"[{c.vertex_count}, 4]; re-export the model")
    if f.get("closure.pose.dtype", str) != "float32":
        raise ManifestError(f"{where}: field closure.pose.dtype is {f.m['closure']['pose']['dtype']!r}, expected 'float32'")
    lo = f.get("closure.from", float, minimum=0.0, maximum=1.0)
    hi = f.get("closure.to", float, minimum=0.0, maximum=1.0)
    if not lo < hi:
        raise ManifestError(f"{where}: fields closure.from ({lo}) and closure.to ({hi}) need from < to")
    return ClosureRange(lo, hi)


def _articulation(f: "_Fields", c: Contract, where: str) -> Articulation:
    """The articulation block's gain and dead zone, its weights' shape checked against the model."""
    from .articulation import MAX_GAIN

    f.get("articulation.weights.file", str)
    shape = f.get("articulation.weights.shape", list)
    if len(shape) != 1 or f.get("articulation.weights.shape.0", int) != c.vertex_count:
        raise ManifestError(f"{where}: field articulation.weights.shape is {shape!r}, expected [{c.vertex_count}]; "
                            "re-export the model")
    if f.get("articulation.weights.dtype", str) != "float32":
        raise ManifestError(f"{where}: field articulation.weights.dtype is "
                            f"{f.m['articulation']['weights']['dtype']!r}, expected 'float32'")
    gain = f.get("articulation.gain", float, positive=True)
    if gain > MAX_GAIN:
        raise ManifestError(f"{where}: field articulation.gain is {gain!r}, expected a value in (0, {MAX_GAIN:g}]")
    return Articulation(gain, f.get("articulation.dead_zone", float, minimum=0.0))


_KINDS = {int: "an integer", float: "a number", str: "a string", dict: "an object", list: "a list", bool: "true or false"}


class _Fields:
    """Typed access to a parsed manifest by dotted field name (list items by index); every
    defect is a ManifestError naming the file and the field."""

    def __init__(self, m, where: str):
        if not isinstance(m, dict):
            raise ManifestError(f"{where}: the top level is {_describe(m)}, expected a JSON object; "
                                "is it a model manifest? Re-export the model")
        self.m, self.where = m, where

    def get(self, dotted: str, kind: type, optional: bool = False, positive: bool = False,
            minimum: float | None = None, maximum: float | None = None):
        value = self.m
        parts = dotted.split(".")
        for i, part in enumerate(parts):
            if isinstance(value, list) and part.isdigit() and int(part) < len(value):
                value = value[int(part)]
            elif isinstance(value, dict) and part in value:
                value = value[part]
            elif isinstance(value, (dict, list)):
                if optional:
                    return None
                raise ManifestError(f"{self.where}: field {dotted} is missing; the manifest is incomplete: re-export the model")
            else:
                raise ManifestError(f"{self.where}: field {'.'.join(parts[:i])} is {_describe(value)}, expected an object")
        ok = isinstance(value, kind) and not (isinstance(value, bool) and kind is not bool)
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value, ok = float(value), True
        if kind is int and isinstance(value, float) and value.is_integer():
            value, ok = int(value), True  # 16000.0 is read as 16000
        if kind is float and ok and not math.isfinite(value):
            ok = False
        if not ok:
            raise ManifestError(f"{self.where}: field {dotted} is {_describe(value)}, expected {_KINDS[kind]}"
                                f"{' (finite)' if kind is float else ''}; the manifest is damaged: re-export the model")
        if (positive and not value > 0) or (minimum is not None and value < minimum) \
                or (maximum is not None and value > maximum):
            bound = "> 0" if positive else (f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]")
            raise ManifestError(f"{self.where}: field {dotted} is {value!r}, expected a value {bound}")
        return value


def _describe(value) -> str:
    if isinstance(value, (dict, list)) or value is None:
        return "an object" if isinstance(value, dict) else "a list" if isinstance(value, list) else "null"
    kind = "a boolean" if isinstance(value, bool) else "a string" if isinstance(value, str) else "a number"
    return f"{kind} ({json.dumps(value)[:60]})"


_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*:")
_SHA256 = re.compile(r"^[0-9a-f]{64}$")


def _path_defect(name: str) -> str | None:
    """Why `name` is not a plain relative path inside a folder, or None."""
    if name == "":
        return "is empty"
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in name):
        return "contains a control character"
    if "\\" in name:
        return "contains a backslash (paths are /-separated)"
    if _SCHEME.match(name):
        return "is a URL or carries a drive or scheme prefix"
    if name.startswith("/"):
        return "is an absolute path"
    if ".." in name.split("/"):
        return "has a '..' component, which leaves the model folder"
    return None


def resolve_model_file(folder: Path, name, field_name: str, where: str) -> Path:
    """The file `name` (a manifest's value of `field_name`) inside `folder`; a ManifestError naming
    the manifest, the field and the value for anything that could reach outside the folder: `..`,
    absolute paths, backslashes, URLs, percent-escapes of any of those, symlinks leading out."""
    if not isinstance(name, str):
        raise ManifestError(f"{where}: field {field_name} is {_describe(name)}, expected a file name (a string)")
    decoded, seen = name, [name]
    for _ in range(4):  # %2e%2e, and %252e%252e decoded twice
        decoded = unquote(decoded)
        if decoded == seen[-1]:
            break
        seen.append(decoded)
    for i, form in enumerate(seen):
        defect = _path_defect(form)
        if defect:
            how = f" once percent-decoded ({form!r})" if i else ""
            raise ManifestError(f"{where}: field {field_name} is {name!r}, which{how} {defect}; a model's files must be "
                                f"relative /-separated paths inside {folder}: fix or re-export the model")
    if len(seen) > 1:
        raise ManifestError(f"{where}: field {field_name} is {name!r}, which contains percent-escapes: the browser would "
                            f"fetch {seen[-1]!r} and this reader {name!r}; name model files without '%'")
    path = folder / name
    root = folder.resolve()
    try:
        target = path.resolve()
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise ManifestError(f"{where}: field {field_name} is {name!r}, which cannot be resolved ({exc})") from exc
    if not target.is_relative_to(root):
        raise ManifestError(f"{where}: field {field_name} is {name!r}, a symlink to {target}, outside the model "
                            f"folder {root}; copy the file into the folder instead")
    return path


def _read_json(path: Path):
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ManifestError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start}); is it really a manifest.json?") from exc
    except OSError as exc:
        raise ManifestError(f"{path}: cannot be read ({exc.strerror})") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ManifestError(f"{path}: not valid JSON ({exc}); re-export the model") from exc
    except RecursionError as exc:
        raise ManifestError(f"{path}: nested too deeply to be a manifest") from exc


def model_files(manifest: dict, folder: Path, where: str) -> dict[str, Path]:
    """Every file the manifest names, by field (`graphs.<g>.file`, `template.file`, `golden.file`,
    `files[<name>]`), each resolved inside `folder` (resolve_model_file)."""
    f = _Fields(manifest, where)
    named = {f"graphs.{g}.file": f.get(f"graphs.{g}.file", str) for g in GRAPHS}
    named["template.file"] = f.get("template.file", str)
    if f.get("closure", dict, optional=True) is not None:
        named[f"graphs.{CLOSURE_GRAPH}.file"] = f.get(f"graphs.{CLOSURE_GRAPH}.file", str)
        named["closure.pose.file"] = f.get("closure.pose.file", str)
    if f.get("articulation", dict, optional=True) is not None:
        named["articulation.weights.file"] = f.get("articulation.weights.file", str)
    if f.get("golden", dict, optional=True) is not None:
        named["golden.file"] = f.get("golden.file", str)
    out = {k: resolve_model_file(folder, v, k, where) for k, v in named.items()}
    for name in f.get("files", dict):
        key = f"files[{name!r}]"
        out[key] = resolve_model_file(folder, name, f"files (key {name!r})", where)
        digest = manifest["files"][name]
        if not (isinstance(digest, str) and _SHA256.match(digest)):
            raise ManifestError(f"{where}: field {key} is {_describe(digest)}, expected a sha256 (64 lowercase hex digits)")
    return out


def read_manifest(folder: str | Path, verify: bool = True) -> dict:
    """manifest.json of a model folder, its schema and fields checked, every file it names resolved
    inside the folder, and (verify) every file's sha256, the template's own hash included."""
    folder = Path(folder)
    path = folder / "manifest.json"
    where = str(path)
    if not path.is_file():
        raise ManifestError(f"{path}: missing; export a model with `facepolicy export`")
    if not path.resolve().is_relative_to(folder.resolve()):
        raise ManifestError(f"{path}: a symlink to {path.resolve()}, outside the model folder; copy it into the folder")
    manifest = _read_json(path)
    f = _Fields(manifest, where)
    version = manifest.get("schema_version")
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
        raise ManifestError(f"{path}: schema_version {version!r}, this code reads "
                            f"{', '.join(map(str, READABLE_VERSIONS[:-1]))} and {READABLE_VERSIONS[-1]}")
    Contract.from_manifest(manifest, where)  # refuses a malformed or inconsistent one
    paths = model_files(manifest, folder, where)
    template_sha = f.get("template.sha256", str)
    if not _SHA256.match(template_sha):
        raise ManifestError(f"{where}: field template.sha256 is {template_sha!r}, expected a sha256 (64 lowercase hex "
                            "digits); re-export the model")
    files = manifest["files"]
    template_name = manifest["template"]["file"]
    if template_name in files and files[template_name] != template_sha:
        raise ManifestError(f"{where}: field template.sha256 ({template_sha[:16]}...) and files[{template_name!r}] "
                            f"({files[template_name][:16]}...) disagree; the manifest was altered: re-export the model")
    if verify:
        for name, expected in files.items():
            p = paths[f"files[{name!r}]"]
            if not p.is_file():
                raise ManifestError(f"{path}: lists {name}, which is missing from {folder}")
            actual = sha256_file(p)
            if actual != expected:
                raise ManifestError(f"{p}: sha256 {actual[:16]}... does not match the manifest's {expected[:16]}...; "
                                    "the folder was altered after export: re-export it")
        for g in GRAPHS:
            if manifest["graphs"][g]["file"] not in files:
                raise ManifestError(f"{path}: graph file of {g} is not covered by the manifest's hashes")
        if "closure" in manifest:
            for what, name in (("closure graph", manifest["graphs"][CLOSURE_GRAPH]["file"]),
                               ("closure pose", manifest["closure"]["pose"]["file"])):
                if name not in files:
                    raise ManifestError(f"{path}: the {what} file {name} is not covered by the manifest's hashes")
        if "articulation" in manifest and manifest["articulation"]["weights"]["file"] not in files:
            raise ManifestError(f"{path}: the articulation weights file {manifest['articulation']['weights']['file']} "
                                "is not covered by the manifest's hashes")
        template = paths["template.file"]
        if not template.is_file():
            raise ManifestError(f"{path}: field template.file names {template_name}, which is missing from {folder}")
        if template_name not in files:
            actual = sha256_file(template)
            if actual != template_sha:
                raise ManifestError(f"{template}: sha256 {actual[:16]}... does not match the manifest's template.sha256 "
                                    f"{template_sha[:16]}...; the template was altered after export: re-export the model")
    return manifest


def build_manifest(cfg, graphs: dict, template, folder: Path, trained: bool, golden: dict, training: dict | None,
                   opset: int, closure: ClosureRange | None = None, articulation: dict | None = None) -> dict:
    """The manifest of an export of a model with config `cfg` into `folder` (every file but the
    manifest already written there), with closure guidance when `closure` is given and the
    `articulation` block (articulation.manifest_block) when given."""
    from .closure import manifest_block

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
        **({"closure": manifest_block(closure, c.vertex_count)} if closure else {}),
        **({"articulation": articulation} if articulation else {}),
        "config": cfg.to_dict(),  # provenance: the training-side config, read by no runtime
    }
    if training is not None:
        manifest["training"] = training
    manifest["files"] = folder_hashes(folder)
    return manifest


def folder_hashes(folder: Path) -> dict[str, str]:
    """The manifest's `files` block: the sha256 of every file in `folder` but the manifest."""
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != "manifest.json")
    return {str(p.relative_to(folder)): sha256_file(p) for p in files}
