"""`facepolicy distill-encoder`: an exported model gets a student audio encoder that learned its
teacher's features; the other graphs stay byte for byte, the golden run and the audio encoder's
case are those of the student, a second run resumes from the work folder, and misuse is a
one-line error."""
import json

import numpy as np
import pytest

pytest.importorskip("torch")

from facepolicy.cli import main  # noqa: E402
from facepolicy.contract.manifest import read_manifest  # noqa: E402
from facepolicy.contract.runtimes import OnnxRuntime  # noqa: E402
from golden_replay import golden, replay_golden_stream  # noqa: E402
from test_closure_probe import folder_bytes, probed, retrofit_source  # noqa: E402,F401 - probed: a guided model fixture
from test_realvoice_continuous import write_corpus  # noqa: E402

STEPS = 400


def distill(source, corpus, out, work, *extra):
    return main(["distill-encoder", str(source), "--data", str(corpus), "--out", str(out), "--work", str(work),
                 "--windows", "96", "--val-windows", "32", "--steps", str(STEPS), "--batch", "16",
                 "--channels", "16", "--dilations", "1,2", *extra])


@pytest.fixture(scope="module")
def distilled(tmp_path_factory):
    root, source, before = retrofit_source(tmp_path_factory, "distill")
    corpus = write_corpus(root / "corpus-mini")
    assert distill(source, corpus, root / "student", root / "work") == 0
    return root, corpus, source, before


def test_only_the_audio_encoder_is_replaced(distilled):
    root, _, source, before = distilled
    src, m = read_manifest(source), read_manifest(root / "student")  # every hash checked
    assert m["files"]["audio_encoder.onnx"] != src["files"]["audio_encoder.onnx"]
    for g in ("perception", "denoiser"):
        assert m["files"][m["graphs"][g]["file"]] == src["files"][src["graphs"][g]["file"]]
    assert m["graphs"] == src["graphs"]  # the contract is the teacher's: same window in, same features out
    info = m["training"]["audio_encoder_distillation"]
    assert info["steps"] == STEPS and info["dilations"] == [1, 2] and info["teacher"].endswith(src["files"]["audio_encoder.onnx"] + ")")
    assert "trained to reproduce the features" in (root / "student" / "NOTICE").read_text()
    assert folder_bytes(source) == before


def test_the_student_learned_the_teachers_features(distilled):
    """The student explains much of the teacher's per-channel variance: predicting each channel's
    mean would leave all of it (1.0). The mini corpus has no validation split, so none is reported."""
    root = distilled[0]
    info = read_manifest(root / "student")["training"]["audio_encoder_distillation"]
    assert info["train_unexplained"] < 0.6 and "val_unexplained" not in info, info


def test_the_golden_run_and_the_audio_case_are_the_students(distilled):
    root, _, source, _ = distilled
    out = root / "student"
    np.testing.assert_allclose(*replay_golden_stream(out), atol=1e-5)
    index, tensor = golden(out)
    case = index["cases"]["audio_encoder"]
    got = OnnxRuntime(out, threads=1).encode_audio(tensor(case["inputs"]["audio"])[0])
    np.testing.assert_allclose(got, tensor(case["outputs"]["audio_features"])[0], atol=1e-4)
    old_index, old_tensor = golden(source)
    assert not np.allclose(old_tensor(old_index["cases"]["audio_encoder"]["outputs"]["audio_features"]),
                           tensor(case["outputs"]["audio_features"]), atol=1e-4)
    assert {t["file"] for t in index["tensors"].values()} == {p.name for p in (out / "golden").glob("*.bin")}


def test_a_second_run_resumes_from_the_work_folder(distilled, capsys):
    root, corpus, source, _ = distilled
    cache = sorted((root / "work").glob("pairs-*.npz"))
    assert len(cache) == 1
    stamp = cache[0].stat().st_mtime_ns
    capsys.readouterr()
    assert distill(source, corpus, root / "again", root / "work") == 0
    assert f"resumed at step {STEPS}" in capsys.readouterr().out
    assert cache[0].stat().st_mtime_ns == stamp  # the windows were not drawn again
    a, b = read_manifest(root / "student"), read_manifest(root / "again")
    assert a["files"]["audio_encoder.onnx"] == b["files"]["audio_encoder.onnx"]


def test_misuse_is_a_message(distilled, tmp_path):
    root, corpus, source, _ = distilled
    with pytest.raises(SystemExit, match="is the model folder itself"):
        distill(source, corpus, source, tmp_path / "w")
    with pytest.raises(SystemExit, match="--dilations '1,x'"):
        distill(source, corpus, tmp_path / "x", tmp_path / "w", "--dilations", "1,x")
    with pytest.raises(SystemExit, match="a student of other settings"):
        distill(source, corpus, tmp_path / "y", root / "work", "--lr", "0.01")
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
    assert json.loads((root / "student" / "manifest.json").read_text())["files"]


def test_closure_weight_weighs_the_rows_the_detector_hears(probed, tmp_path):
    """On a guided model, rows where its detector fires on the teacher's features (or beside
    them) weigh more; the student is trained and its folder keeps the detector."""
    from facepolicy.training.distill_encoder import closure_probabilities, row_weights

    guided, corpus = probed[0], probed[1]
    rt = OnnxRuntime(guided, threads=1)
    feats = np.random.default_rng(0).standard_normal((3, rt.contract.horizon, 16)).astype(np.float32)
    p = closure_probabilities(rt, feats)
    np.testing.assert_allclose(p[1], rt.closure(feats[1]), atol=1e-6)
    w = row_weights(rt, feats, 4.0)
    neighbours = np.maximum.reduce([p, np.pad(p, ((0, 0), (1, 0)))[:, :-1], np.pad(p, ((0, 0), (0, 1)))[:, 1:]])
    np.testing.assert_allclose(w, 1 + 4 * neighbours, atol=1e-6)
    assert distill(guided, corpus, tmp_path / "student", tmp_path / "work", "--closure-weight", "4") == 0
    m = read_manifest(tmp_path / "student")
    assert m["training"]["audio_encoder_distillation"]["closure_weight"] == 4 and "closure" in m


def test_closure_weight_needs_a_detector(distilled, tmp_path):
    root, corpus, source, _ = distilled
    with pytest.raises(SystemExit, match="no closure detector to weigh rows by"):
        distill(source, corpus, tmp_path / "x", tmp_path / "w", "--closure-weight", "2")
