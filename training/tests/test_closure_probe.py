"""`facepolicy closure-probe`: an exported model (the shipped one, schema 1) gains closure guidance
without its checkpoint: the written folder reads as schema 3 with its three graphs untouched, the
golden run replays guided, the source folder is left as it was, and misuse is a one-line error."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from facepolicy.cli import main  # noqa: E402
from facepolicy.contract.manifest import read_manifest  # noqa: E402
from facepolicy.contract.runtimes import OnnxRuntime  # noqa: E402
from facepolicy.contract.stream import run_stream  # noqa: E402
from test_realvoice_continuous import MODEL, write_corpus  # noqa: E402


@pytest.fixture(scope="module")
def probed(tmp_path_factory):
    if not (MODEL / "manifest.json").is_file():
        pytest.skip("models/default is missing")
    root = tmp_path_factory.mktemp("probe")
    corpus = write_corpus(root / "corpus-mini")
    before = {p.name: p.read_bytes() for p in MODEL.rglob("*") if p.is_file()}
    assert main(["closure-probe", str(MODEL), "--data", str(corpus), "--out", str(root / "guided"), "--windows", "48",
                 "--closure-guidance", "0.3", "0.7"]) == 0
    return root / "guided", corpus, before


def test_the_shipped_model_gains_guidance_and_keeps_its_graphs(probed):
    out, _, before = probed
    src, m = read_manifest(MODEL), read_manifest(out)
    assert src["schema_version"] == 1 and m["schema_version"] == 3
    assert m["scheduler"]["ddim_steps"] == src["scheduler"]["default_steps"]
    assert m["closure"]["from"] == 0.3 and m["closure"]["to"] == 0.7 and "probe" in m["closure"]["method"]
    for g in ("audio_encoder", "perception", "denoiser"):
        assert m["files"][m["graphs"][g]["file"]] == src["files"][src["graphs"][g]["file"]]
    assert {"closure.onnx", "closure.bin"} <= set(m["files"])
    # The source folder is not touched.
    assert {p.name: p.read_bytes() for p in MODEL.rglob("*") if p.is_file()} == before


def test_the_rewritten_golden_run_replays_guided(probed):
    out, _, _ = probed
    index = json.loads((out / "golden" / "index.json").read_text())

    def tensor(name):
        spec = index["tensors"][name]
        return np.fromfile(out / "golden" / spec["file"], "<f4").reshape(spec["shape"])

    s = index["stream"]
    noises = [tensor(x["noise"]) for x in s["steps"]]
    rt = OnnxRuntime(out, threads=1)
    guided = run_stream(rt, tensor(s["audio"]), ddim_steps=s["ddim_steps"], noise=lambda i, sh: noises[i],
                        initial_noise_scale=s["noise_scale"])
    np.testing.assert_allclose(guided.frames, tensor(s["frames"]), atol=1e-5)
    assert all("closure" in x for x in s["steps"]) and "closure" in index["cases"]
    case = index["cases"]["closure"]
    np.testing.assert_allclose(rt.closure(tensor(case["inputs"]["audio_features"])[0]),
                               tensor(case["outputs"]["closure"])[0], atol=1e-5)
    # Every tensor the index lists is a file, and no file is left that it does not list.
    assert {t["file"] for t in index["tensors"].values()} == {p.name for p in (out / "golden").glob("*.bin")}


def test_misuse_is_a_message(probed, tmp_path):
    out, corpus, _ = probed
    with pytest.raises(SystemExit, match="already has closure guidance"):
        main(["closure-probe", str(out), "--data", str(corpus), "--out", str(tmp_path / "x"), "--closure-guidance", "0.3", "0.7"])
    with pytest.raises(SystemExit, match="is the model folder itself"):
        main(["closure-probe", str(out), "--data", str(corpus), "--out", str(out), "--closure-guidance", "0.3", "0.7"])
    with pytest.raises(SystemExit, match="from < to|from 0.7, to 0.3"):
        main(["closure-probe", str(MODEL), "--data", str(corpus), "--out", str(tmp_path / "y"), "--closure-guidance", "0.7", "0.3"])
    assert not (tmp_path / "y").exists()


def test_the_exported_detector_computes_what_was_fitted():
    import torch

    from facepolicy.training.closure_probe import Probe

    rng = np.random.default_rng(0)
    feats = rng.standard_normal((40, 16, 8)).astype(np.float32)
    sealed = (feats[..., 0] + np.roll(feats[..., 1], 1, axis=1) > 1).astype(np.float32)  # needs the neighbour row
    probe = Probe(8, context=1, hidden=16, seed=0)
    probe.fit(feats, sealed, epochs=200)
    with torch.no_grad():
        graph = probe.graph_module()(torch.from_numpy(feats)).numpy()
    np.testing.assert_allclose(graph, probe.predict(feats), atol=1e-5)
    assert np.mean((probe.predict(feats) > 0.5) == (sealed > 0)) > 0.9  # it learned the rule, context included
