"""`facepolicy closure-probe`: an exported model without guidance gains it without its checkpoint:
the written folder reads as schema 3 with its three graphs untouched (a schema-1 manifest is
upgraded), the golden run replays guided, the source folder is left as it was, and misuse is a
one-line error."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from facepolicy.cli import main  # noqa: E402
from facepolicy.contract.manifest import SCHEMA_VERSION, read_manifest  # noqa: E402
from facepolicy.contract.runtimes import OnnxRuntime  # noqa: E402
from golden_replay import golden, replay_golden_stream  # noqa: E402
from test_realvoice_continuous import MODEL, write_corpus  # noqa: E402


SMALL = dict(audio_channels=32, audio_dim=16, state_dim=16, gru_hidden=16, action_proj=16, down_dims=(32, 32),
             n_groups=4, cond_dim=32, step_embed_dim=16, train_timesteps=20, ddim_steps=2)


def unguided_model(folder: Path) -> Path:
    """A small untrained export without guidance, on the shipped head."""
    import torch

    from facepolicy.contract.export import export_model
    from facepolicy.model.config import ModelConfig
    from facepolicy.model.face_policy import FacePolicy
    from facepolicy.template import load_template

    template = load_template(MODEL)
    torch.manual_seed(0)
    model = FacePolicy(ModelConfig(vertex_count=len(template.neutral), **SMALL), template.neutral).eval()
    with torch.no_grad():
        model.denoiser.out_proj.weight.normal_(0, 0.05)
    return export_model(model, template, folder, trained=False)


def folder_bytes(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def retrofit_source(tmp_path_factory, name: str) -> tuple[Path, Path, dict]:
    """(root, source, its bytes): a folder for a retrofit test with a small unguided model in
    it, on the shipped head, and what the source holds before the command runs (which must not
    change it)."""
    if not (MODEL / "template.glb").is_file():
        pytest.skip("models/default has no template")
    root = tmp_path_factory.mktemp(name)
    source = unguided_model(root / "plain")
    return root, source, folder_bytes(source)


@pytest.fixture(scope="module")
def probed(tmp_path_factory):
    root, source, before = retrofit_source(tmp_path_factory, "probe")
    corpus = write_corpus(root / "corpus-mini")
    assert main(["closure-probe", str(source), "--data", str(corpus), "--out", str(root / "guided"), "--windows", "48",
                 "--closure-guidance", "0.3", "0.7"]) == 0
    return root / "guided", corpus, before, source


def test_the_model_gains_guidance_and_keeps_its_graphs(probed):
    out, _, before, source = probed
    src, m = read_manifest(source), read_manifest(out)
    assert "closure" not in src and m["schema_version"] == SCHEMA_VERSION
    assert m["closure"]["from"] == 0.3 and m["closure"]["to"] == 0.7 and "probe" in m["closure"]["method"]
    for g in ("audio_encoder", "perception", "denoiser"):
        assert m["files"][m["graphs"][g]["file"]] == src["files"][src["graphs"][g]["file"]]
    assert {"closure.onnx", "closure.bin"} <= set(m["files"])
    # The source folder is not touched.
    assert folder_bytes(source) == before


def test_a_schema_1_manifest_is_upgraded():
    from facepolicy.contract.manifest import SCHEMA_VERSION, Contract
    from facepolicy.contract.retrofit import at_current_schema

    m = read_manifest(MODEL, verify=False)
    if m["schema_version"] != 1:  # the shipped model may be newer; make it schema 1 again as the first releases were
        m = json.loads(json.dumps(m))
        m["schema_version"] = 1
        m["scheduler"]["default_steps"] = m["scheduler"].pop("ddim_steps")
        m["windows"].pop("lookahead_samples")
        m.pop("closure", None)
        m["graphs"].pop("closure", None)
    c = Contract.from_manifest(m)
    up = at_current_schema(m, c)
    assert up["schema_version"] == SCHEMA_VERSION and up["scheduler"]["ddim_steps"] == m["scheduler"]["default_steps"]
    assert "default_steps" not in up["scheduler"] and up["windows"]["lookahead_samples"] == c.lookahead_samples
    assert Contract.from_manifest(up).lookahead_samples == c.lookahead_samples


def test_the_rewritten_golden_run_replays_guided(probed):
    out = probed[0]
    np.testing.assert_allclose(*replay_golden_stream(out), atol=1e-5)
    index, tensor = golden(out)
    assert all("closure" in x for x in index["stream"]["steps"]) and "closure" in index["cases"]
    case = index["cases"]["closure"]
    np.testing.assert_allclose(OnnxRuntime(out, threads=1).closure(tensor(case["inputs"]["audio_features"])[0]),
                               tensor(case["outputs"]["closure"])[0], atol=1e-5)
    # Every tensor the index lists is a file, and no file is left that it does not list.
    assert {t["file"] for t in index["tensors"].values()} == {p.name for p in (out / "golden").glob("*.bin")}


def test_misuse_is_a_message(probed, tmp_path):
    out, corpus, _, source = probed
    with pytest.raises(SystemExit, match="already has closure guidance"):
        main(["closure-probe", str(out), "--data", str(corpus), "--out", str(tmp_path / "x"), "--closure-guidance", "0.3", "0.7"])
    with pytest.raises(SystemExit, match="is the model folder itself"):
        main(["closure-probe", str(out), "--data", str(corpus), "--out", str(out), "--closure-guidance", "0.3", "0.7"])
    with pytest.raises(SystemExit, match="has no closure guidance to fit again"):
        main(["closure-probe", str(source), "--data", str(corpus), "--out", str(tmp_path / "z"), "--refit",
              "--closure-guidance", "0.3", "0.7"])
    with pytest.raises(SystemExit, match="from < to|from 0.7, to 0.3"):
        main(["closure-probe", str(source), "--data", str(corpus), "--out", str(tmp_path / "y"), "--closure-guidance", "0.7", "0.3"])
    assert not (tmp_path / "y").exists()


def test_refit_replaces_the_detector_and_keeps_the_graphs(probed, tmp_path):
    """After an audio encoder changes (distill-encoder), the detector is fitted again on the new
    features: here with another width and range, so that the replacement shows."""
    out = probed[0]
    corpus = probed[1]
    assert main(["closure-probe", str(out), "--data", str(corpus), "--out", str(tmp_path / "refit"), "--refit",
                 "--windows", "48", "--hidden", "8", "--closure-guidance", "0.4", "0.8"]) == 0
    old, new = read_manifest(out), read_manifest(tmp_path / "refit")
    assert new["closure"]["probe"]["hidden"] == 8 and (new["closure"]["from"], new["closure"]["to"]) == (0.4, 0.8)
    assert new["files"]["closure.onnx"] != old["files"]["closure.onnx"]
    for g in ("audio_encoder", "perception", "denoiser"):
        assert new["files"][new["graphs"][g]["file"]] == old["files"][old["graphs"][g]["file"]]
    np.testing.assert_allclose(*replay_golden_stream(tmp_path / "refit"), atol=1e-5)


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
