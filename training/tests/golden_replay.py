"""Reading a model folder's golden vectors and replaying its golden stream (for the tests)."""
import json

import numpy as np

from facepolicy.contract.runtimes import OnnxRuntime
from facepolicy.contract.stream import run_stream


def golden(folder):
    """(index, tensor): golden/index.json and a reader of its tensors by name."""
    index = json.loads((folder / "golden" / "index.json").read_text())

    def tensor(name):
        spec = index["tensors"][name]
        dtype = {"float32": "<f4", "int64": "<i8"}[spec["dtype"]]
        return np.fromfile(folder / "golden" / spec["file"], dtype=dtype).reshape(spec["shape"])

    return index, tensor


def replay_golden_stream(folder, runtime=None):
    """(replayed frames, stored frames): the golden stream run again through `runtime` (default:
    the folder's ONNX graphs) with its own audio, noise, K and noise scale."""
    index, tensor = golden(folder)
    s = index["stream"]
    noises = [tensor(x["noise"]) for x in s["steps"]]
    result = run_stream(runtime or OnnxRuntime(folder, threads=1), tensor(s["audio"]), ddim_steps=s["ddim_steps"],
                        noise=lambda i, shape: noises[i], initial_noise_scale=s["noise_scale"], n_frames=s["n_frames"])
    return result.frames, tensor(s["frames"])
