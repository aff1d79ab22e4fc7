"""The shipped model folder (models/default) read through the contract module: its golden streaming
run (with its closure guidance) replays bit for bit, and each golden graph call within the
contract's tolerance (docs/model-contract.md §7)."""
import json
from pathlib import Path

import numpy as np

from facepolicy.contract.manifest import GRAPHS, Contract, read_manifest
from facepolicy.contract.runtimes import OnnxRuntime
from facepolicy.contract.stream import run_stream

MODEL = Path(__file__).resolve().parents[2] / "models" / "default"


def golden():
    index = json.loads((MODEL / "golden" / "index.json").read_text())

    def tensor(name):
        spec = index["tensors"][name]
        dtype = "<" + {"float32": "f4", "int64": "i8"}[spec["dtype"]]
        return np.fromfile(MODEL / "golden" / spec["file"], dtype=dtype).reshape(spec["shape"])

    return index, tensor


def test_golden_stream_of_the_shipped_model_replays_bit_for_bit():
    index, tensor = golden()
    stream = index["stream"]
    rt = OnnxRuntime(MODEL, threads=1)
    scheduler = read_manifest(MODEL)["scheduler"]
    assert rt.contract.ddim_steps == scheduler.get("ddim_steps", scheduler.get("default_steps")) == stream["ddim_steps"]
    noises = [tensor(s["noise"]) for s in stream["steps"]]
    res = run_stream(rt, tensor(stream["audio"]), noise=lambda i, shape: noises[i], record=True,
                     initial_noise_scale=stream["noise_scale"])
    np.testing.assert_array_equal(res.frames, tensor(stream["frames"]))
    for got, want in zip(res.steps, stream["steps"], strict=True):
        assert got["c"] == want["c"]
        np.testing.assert_array_equal(got["audio_window"], tensor(want["audio_window"]))
        np.testing.assert_array_equal(got["actions"], tensor(want["actions"]))
        if "closure" in want:
            np.testing.assert_array_equal(got["closure"], tensor(want["closure"]))


def test_golden_graph_calls_of_the_shipped_model():
    index, tensor = golden()
    rt = OnnxRuntime(MODEL, threads=1)
    for graph in [g for g in index["cases"] if g in rt.sessions]:
        case = index["cases"][graph]
        outs = rt.sessions[graph].run(None, {k: tensor(v) for k, v in case["inputs"].items()})
        for (name, ref), got in zip(case["outputs"].items(), outs):
            np.testing.assert_allclose(got, tensor(ref), atol=index["tolerance"]["graphs"], err_msg=f"{graph}.{name}")
    assert set(GRAPHS) <= set(index["cases"])
    assert Contract.from_manifest(rt.manifest).lookahead_samples == 6668
