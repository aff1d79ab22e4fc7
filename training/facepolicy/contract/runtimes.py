"""The two backends behind the streaming loop's runtime interface (stream.PolicyRuntime): the
exported ONNX graphs on onnxruntime, read through their manifest as the browser reads them, and
the PyTorch model (evaluation of checkpoints, the golden vectors' single calls)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from .closure import GRAPH as CLOSURE_GRAPH, ClosureRange
from .manifest import GRAPHS, Contract, ManifestError, read_manifest


def _read_vertex_floats(path: Path, vertex_count: int, columns: int) -> np.ndarray:
    """A model file of `columns` little-endian float32 per vertex, as (V, columns) float32; a wrong
    size is refused."""
    data = path.read_bytes()
    if len(data) != vertex_count * 4 * columns:
        raise ManifestError(f"{path}: {len(data)} bytes, expected {vertex_count * 4 * columns} ({vertex_count} vertices "
                            f"x {columns} float32); re-export the model")
    return np.frombuffer(data, "<f4").reshape(vertex_count, columns).astype(np.float32)


def read_pose(path: Path, vertex_count: int) -> np.ndarray:
    """closure.bin as (V, 4) float32, little-endian; a wrong size or a non-finite value is refused."""
    pose = _read_vertex_floats(path, vertex_count, 4)
    if not np.all(np.isfinite(pose)) or pose[:, 3].min() < 0 or pose[:, 3].max() > 1:
        raise ManifestError(f"{path}: non-finite positions or weights outside [0, 1]; re-export the model")
    return pose


def read_weights(path: Path, vertex_count: int) -> np.ndarray:
    """articulation.bin as (V,) float32, little-endian; a wrong size or a weight that is not a
    number in [0, 1] is refused, naming the vertex."""
    w = _read_vertex_floats(path, vertex_count, 1)[:, 0]
    bad = ~(np.isfinite(w) & (w >= 0) & (w <= 1))
    if bad.any():
        i = int(np.argmax(bad))
        raise ManifestError(f"{path}: the weight of vertex {i} is {float(w[i])!r}, expected a number in [0, 1]; "
                            "re-export the model")
    return w


class OnnxRuntime:
    """The ONNX graphs of a model folder (onnxruntime, CPU), read through its manifest; or, with
    `contract`, `template` and `files` given (and `pose_file` for a contract with closure
    guidance, `weights_file` for one with an articulation gain), graphs that have no manifest yet (while an export writes its golden vectors).
    verify=False skips the files' hashes (a folder being written whose hashes are not final)."""

    def __init__(self, folder: str | Path, threads: int = 2, contract: Contract | None = None,
                 template: np.ndarray | None = None, files: dict[str, str] | None = None,
                 pose_file: str | None = None, weights_file: str | None = None, verify: bool = True):
        import onnxruntime as ort

        from ..template import load_template

        folder = Path(folder)
        self.manifest = None
        if contract is None:
            self.manifest = read_manifest(folder, verify)
            contract = Contract.from_manifest(self.manifest, str(folder / "manifest.json"))
            template_file = folder / self.manifest["template"]["file"]
            if template_file.name != "template.glb":  # load_template reads the folder's template.glb
                raise ManifestError(f"{folder / 'manifest.json'}: field template.file is "
                                    f"{self.manifest['template']['file']!r}; the template must be a file named "
                                    "template.glb: re-export the model")
            try:
                template = load_template(template_file).neutral
            except Exception as exc:  # noqa: BLE001 - whatever the glTF reader trips on, name the file
                raise ManifestError(f"{template_file}: not a readable template head ({type(exc).__name__}: "
                                    f"{str(exc)[:200]}); re-export the model") from exc
            if template.shape != (contract.vertex_count, 3):
                raise ManifestError(f"{folder}: template has {template.shape[0]} vertices, model expects {contract.vertex_count}")
            files = {g: self.manifest["graphs"][g]["file"] for g in GRAPHS}
            if contract.closure is not None:
                files[CLOSURE_GRAPH] = self.manifest["graphs"][CLOSURE_GRAPH]["file"]
                pose_file = self.manifest["closure"]["pose"]["file"]
            if contract.articulation is not None:
                weights_file = self.manifest["articulation"]["weights"]["file"]
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        self.folder, self.contract, self.template = folder, contract, np.asarray(template, np.float32)
        self.closure_pose = read_pose(folder / pose_file, contract.vertex_count) if contract.closure else None
        self.articulation_weights = (read_weights(folder / weights_file, contract.vertex_count)
                                     if contract.articulation else None)
        self.sessions = {}
        for g in GRAPHS + ((CLOSURE_GRAPH,) if contract.closure else ()):
            try:
                self.sessions[g] = ort.InferenceSession(str(folder / files[g]), opts, providers=["CPUExecutionProvider"])
            except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own types: name the file
                raise ManifestError(f"{folder / files[g]}: onnxruntime cannot load the {g} graph "
                                    f"({type(exc).__name__}: {str(exc)[:200]}); re-export the model") from exc

    def _run(self, graph: str, **feeds) -> np.ndarray:
        """One call on a batch of 1: each feed gets a leading batch axis, the output loses it."""
        return self.sessions[graph].run(None, {k: v[None] for k, v in feeds.items()})[0][0]

    def encode_audio(self, window: np.ndarray) -> np.ndarray:
        return self._run("audio_encoder", audio=window.astype(np.float32))

    def observe(self, states: np.ndarray, features: np.ndarray) -> np.ndarray:
        return self._run("perception", states=states.astype(np.float32), audio_features=features.astype(np.float32))

    def predict_noise(self, noisy: np.ndarray, t: int, obs: np.ndarray) -> np.ndarray:
        return self._run("denoiser", noisy_actions=noisy.astype(np.float32), timestep=np.array(t, np.int64),
                         observation=obs.astype(np.float32))

    def closure(self, features: np.ndarray) -> np.ndarray:
        return self._run(CLOSURE_GRAPH, audio_features=features.astype(np.float32))


class TorchRuntime:
    """A model.face_policy.FacePolicy behind the same interface, on the contract its config exports
    to; with `closure` (a guidance range) and `closure_pose` ((V, 4), closure.sealed_lips_pose), guided;
    with `articulation` and `articulation_weights` ((V,), articulation.mouth_weights), with a gain."""

    def __init__(self, model, closure: ClosureRange | None = None, closure_pose: np.ndarray | None = None,
                 articulation=None, articulation_weights: np.ndarray | None = None):
        if (closure is None) != (closure_pose is None):
            raise ValueError("closure guidance needs both a range and a pose")
        if (articulation is None) != (articulation_weights is None):
            raise ValueError("an articulation gain needs both its setting and its weights")
        self.model = model.eval()
        self.contract = replace(Contract.from_config(model.cfg), closure=closure, articulation=articulation)
        self.closure_pose = closure_pose
        self.articulation_weights = articulation_weights
        self.template = model.template.cpu().numpy()

    def _call(self, method: str, *arrays) -> np.ndarray:
        import torch

        with torch.no_grad():
            return getattr(self.model, method)(*(torch.as_tensor(a)[None] for a in arrays)).numpy()[0]

    def encode_audio(self, window):
        return self._call("encode_audio", window)

    def observe(self, states, features):
        return self._call("observe", states, features)

    def predict_noise(self, noisy, step, obs):
        return self._call("predict_noise", noisy, np.array(step, np.int64), obs)

    def closure(self, features):
        return self._call("detect_closure", features)

    def predict_clean(self, noisy, step, obs):
        return self._call("predict_clean", noisy, np.array(step, np.int64), obs)
