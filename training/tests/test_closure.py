"""Closure guidance (docs/model-contract.md 6a): the export carries the detector graph and the
sealed-lips pose, the golden run replays guided in both backends, the pull closes the lips where
the detector is sure and leaves the face alone where it is not, and broken closure fields are refused."""
import json
import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from facepolicy.animation.visemes import VISEME_ID  # noqa: E402
from facepolicy.contract.closure import POSE_FILE, ClosureRange, guide_frames, sealed_lips_pose  # noqa: E402
from facepolicy.contract.export import export_model  # noqa: E402
from facepolicy.contract.manifest import SCHEMA_VERSION, ManifestError, read_manifest, sha256_file  # noqa: E402
from facepolicy.contract.runtimes import OnnxRuntime, TorchRuntime  # noqa: E402
from facepolicy.contract.stream import run_stream  # noqa: E402
from facepolicy.evaluate.metrics import mouth_opening, mouth_vertices  # noqa: E402
from facepolicy.model.config import ModelConfig  # noqa: E402
from facepolicy.model.face_policy import FacePolicy  # noqa: E402
from golden_replay import golden  # noqa: E402

SMALL = dict(audio_channels=32, audio_dim=16, state_dim=16, gru_hidden=16, action_proj=16, down_dims=(32, 32),
             n_groups=4, cond_dim=32, step_embed_dim=16, train_timesteps=20, ddim_steps=2)
RANGE = ClosureRange(0.3, 0.8)


@pytest.fixture(scope="module")
def guided(template, tmp_path_factory):
    torch.manual_seed(0)
    model = FacePolicy(ModelConfig(vertex_count=len(template.neutral), **SMALL), template.neutral).eval()
    with torch.no_grad():
        model.denoiser.out_proj.weight.normal_(0, 0.05)
        model.viseme_head.weight.normal_(0, 0.05)  # a detector whose p varies with the audio ...
        model.viseme_head.bias[VISEME_ID["PP"]] = 3.0  # ... around 0.6, inside the guidance range
    folder = export_model(model, template, tmp_path_factory.mktemp("models") / "guided", trained=False, closure=RANGE)
    return model, folder


def test_the_export_carries_the_detector_and_the_pose(guided):
    _, folder = guided
    m = read_manifest(folder)
    assert m["schema_version"] == SCHEMA_VERSION
    assert m["closure"]["from"] == RANGE.lo and m["closure"]["to"] == RANGE.hi
    assert m["graphs"]["closure"]["outputs"][0]["name"] == "closure"
    assert {"closure.onnx", POSE_FILE} <= set(m["files"])
    rt = OnnxRuntime(folder, threads=1)
    assert rt.contract.closure == RANGE and rt.closure_pose.shape == (m["vertex_count"], 4)


def test_the_guided_golden_run_replays_in_both_backends(guided, template):
    model, folder = guided
    index, tensor = golden(folder)
    case = index["cases"]["closure"]
    p = OnnxRuntime(folder, threads=1).closure(tensor(case["inputs"]["audio_features"])[0])
    np.testing.assert_allclose(p, tensor(case["outputs"]["closure"])[0], atol=1e-5)
    s = index["stream"]
    noises = [tensor(x["noise"]) for x in s["steps"]]
    audio, expected = tensor(s["audio"]), tensor(s["frames"])
    pose = sealed_lips_pose(template)
    for rt in (OnnxRuntime(folder, threads=1), TorchRuntime(model, RANGE, pose)):
        got = run_stream(rt, audio, noise=lambda i, shape: noises[i], initial_noise_scale=s["noise_scale"])
        np.testing.assert_allclose(got.frames, expected, atol=1e-5)
    plain = run_stream(OnnxRuntime(folder, threads=1), audio, noise=lambda i, shape: noises[i],
                       initial_noise_scale=s["noise_scale"], closure=None)
    # The guidance acted in the golden run (else the browser's copy of it would go untested) ...
    assert np.abs(plain.frames - expected).max() > 1e-4
    # ... on the lips, not on the upper face (in the first step's frames: later steps observe a
    # guided history, so the whole face may answer).
    first = slice(1, 1 + model.cfg.n_act)
    assert np.abs(plain.frames[first][:, template.lip] - expected[first][:, template.lip]).max() > 1e-4
    assert np.abs(plain.frames[first][:, template.upper_face] - expected[first][:, template.upper_face]).max() == 0


def test_a_sure_detector_seals_the_lips_and_an_unsure_one_changes_nothing(template):
    pose = sealed_lips_pose(template)
    pair = mouth_vertices(template)
    neutral_gap = mouth_opening(template.neutral[None].astype(np.float64), pair)[0]
    w = np.zeros((1, len(template.morph_names)), np.float32)
    w[0, template.morph_names.index("jawOpen")] = 0.5
    open_mouth = np.repeat(template.vertices(w), 3, axis=0)
    out = guide_frames(open_mouth, np.array([0.9, 0.05, 0.3], np.float32), pose, 0.1, 0.5)
    gaps = (mouth_opening(out.astype(np.float64), pair) - neutral_gap) * 1e3
    before = (mouth_opening(open_mouth.astype(np.float64), pair) - neutral_gap) * 1e3
    assert abs(gaps[0]) < 1.0  # sealed: within the checks' 1 mm of the neutral gap
    np.testing.assert_array_equal(out[1], open_mouth[1])  # p below `from`: untouched
    assert abs(gaps[0]) < gaps[2] < before[2]  # halfway strength: partly closed
    far = pose[:, 3] == 0
    assert far.any() and np.array_equal(out[0][far], open_mouth[0][far])
    assert pose[template.lip, 3].min() == 1.0 and 0 <= pose[:, 3].min() and pose[:, 3].max() <= 1


def test_a_non_finite_probability_is_refused(template):
    frames = np.repeat(template.neutral[None], 2, axis=0).astype(np.float32)
    with pytest.raises(ValueError, match="non-finite probabilities"):
        guide_frames(frames, np.array([0.5, np.nan], np.float32), sealed_lips_pose(template), 0.1, 0.5)


def copy_with(folder, tmp_path, edit):
    dst = tmp_path / "m"
    shutil.copytree(folder, dst)
    m = json.loads((dst / "manifest.json").read_text())
    edit(m, dst)
    (dst / "manifest.json").write_text(json.dumps(m))
    return dst


@pytest.mark.parametrize("edit, pattern", [
    (lambda m, d: m["closure"].update({"from": 0.5, "to": 0.4}), r"closure.from \(0.5\) and closure.to \(0.4\)"),
    (lambda m, d: m["closure"].update({"to": 1.5}), r"closure.to is 1.5"),
    (lambda m, d: m["closure"]["pose"].update({"shape": [12, 4]}), r"closure.pose.shape"),
    (lambda m, d: m["closure"].update({"graph": "other"}), r"closure.graph"),
    (lambda m, d: m["files"].pop(POSE_FILE), r"closure pose file closure.bin is not covered"),
    (lambda m, d: m["closure"]["pose"].update({"file": "../closure.bin"}), r"closure.pose.file .*'\.\.'"),
    (lambda m, d: m.pop("closure"), r"graphs.closure is there but the closure block is not"),
])
def test_broken_closure_fields_are_refused_with_the_field_named(guided, tmp_path, edit, pattern):
    dst = copy_with(guided[1], tmp_path, edit)
    with pytest.raises(ManifestError, match=pattern):
        OnnxRuntime(dst, threads=1)


def test_a_pose_file_of_the_wrong_size_is_named(guided, tmp_path):
    def truncate(m, d):
        (d / POSE_FILE).write_bytes((d / POSE_FILE).read_bytes()[:100])
        m["files"][POSE_FILE] = sha256_file(d / POSE_FILE)

    with pytest.raises(ManifestError, match=r"closure.bin: 100 bytes, expected"):
        OnnxRuntime(copy_with(guided[1], tmp_path, truncate), threads=1)


def test_a_schema_2_manifest_runs_unguided(guided, tmp_path):
    rt = OnnxRuntime(copy_with(guided[1], tmp_path, lambda m, d: m.update({"schema_version": 2})), threads=1)
    assert rt.contract.closure is None and rt.closure_pose is None


def test_guidance_for_a_model_without_a_detector_is_a_message(guided, template, tmp_path):
    from facepolicy.cli import main

    model, _ = guided
    plain = export_model(model, template, tmp_path / "plain", trained=False)
    with pytest.raises(SystemExit, match="no closure detector; re-export it with --closure-guidance"):
        main(["realvoice", "--model", str(plain), "--template", str(template.path), "--closure-guidance", "0.3", "0.7",
              "--limit", "1", "--no-baselines", "--conditions", "silence"])
