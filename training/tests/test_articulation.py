"""Articulation gain (docs/model-contract.md 6b): large mouth motions are scaled on the emitted
frames and small ones are not, the history keeps the loop's own frames, the export and the
`articulate` command carry the gain into the golden run, and broken fields are refused by name."""
import json
import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from facepolicy.cli import main  # noqa: E402
from facepolicy.contract import articulation as AR  # noqa: E402
from facepolicy.contract.closure import ClosureRange  # noqa: E402
from facepolicy.contract.export import export_model  # noqa: E402
from facepolicy.contract.manifest import Contract, ManifestError, folder_hashes, read_manifest  # noqa: E402
from facepolicy.contract.runtimes import OnnxRuntime  # noqa: E402
from facepolicy.contract.stream import gaussian_noise, run_stream  # noqa: E402
from facepolicy.evaluate.sources import loop_of, with_articulation  # noqa: E402
from facepolicy.model.config import ModelConfig  # noqa: E402
from facepolicy.model.face_policy import FacePolicy  # noqa: E402
from golden_replay import replay_golden_stream  # noqa: E402

SMALL = dict(audio_channels=32, audio_dim=16, state_dim=16, gru_hidden=16, action_proj=16, down_dims=(32, 32),
             n_groups=4, cond_dim=32, step_embed_dim=16, train_timesteps=20, ddim_steps=2)
GAIN = AR.Articulation(1.5, 0.0003)


@pytest.fixture(scope="module")
def model(template):
    torch.manual_seed(0)
    m = FacePolicy(ModelConfig(vertex_count=len(template.neutral), **SMALL), template.neutral).eval()
    with torch.no_grad():
        m.denoiser.out_proj.weight.normal_(0, 0.05)  # an untrained model that moves the face
    return m


@pytest.fixture(scope="module")
def plain(model, template, tmp_path_factory):
    import copy

    return export_model(copy.deepcopy(model), template, tmp_path_factory.mktemp("models") / "plain", trained=False,
                        closure=ClosureRange(0.3, 0.8))


@pytest.fixture(scope="module")
def gained(model, template, tmp_path_factory):
    import copy

    return export_model(copy.deepcopy(model), template, tmp_path_factory.mktemp("models") / "gained", trained=False,
                        closure=ClosureRange(0.3, 0.8), articulation=GAIN)


def audio(seconds=1.2, seed=3):
    rng = np.random.default_rng(seed)
    t = np.arange(int(16000 * seconds)) / 16000
    return (0.3 * np.sin(2 * np.pi * 180 * t) * (1 + np.sin(2 * np.pi * 3 * t)) + 0.02 * rng.standard_normal(len(t))).astype(np.float32)


def test_small_motions_are_left_alone_and_large_ones_scaled(template):
    V = len(template.neutral)
    w = np.zeros(V, np.float32)
    w[:3] = [1.0, 0.5, 1.0]
    d = np.zeros((2, V, 3), np.float32)
    d[0, 0] = [0.0002, 0, 0]  # inside the dead zone
    d[1, 0] = [0, 0.004, 0]  # beyond it, weight 1
    d[1, 1] = [0, 0, 0.004]  # beyond it, weight 0.5
    d[1, 3] = [0.004, 0, 0]  # weight 0: never scaled
    frames = (template.neutral[None] + d).astype(np.float32)
    out = AR.articulate_frames(frames, template.neutral, w, 1.5, 0.001)
    moved = np.linalg.norm(out.astype(np.float64) - template.neutral, axis=-1)
    assert np.array_equal(out[0], frames[0])
    assert moved[1, 0] == pytest.approx(0.004 + 0.5 * 0.003, rel=1e-5)
    assert moved[1, 1] == pytest.approx(0.004 + 0.25 * 0.003, rel=1e-5)
    assert np.array_equal(out[1, 3], frames[1, 3]) and np.array_equal(out[1, 4:], frames[1, 4:])
    # Gain 1 is exactly no change, and a gain below 1 calms the face instead.
    assert np.array_equal(AR.articulate_frames(frames, template.neutral, w, 1.0, 0.001), frames)
    assert moved[1, 0] > np.linalg.norm(AR.articulate_frames(frames, template.neutral, w, 0.5, 0.001)[1, 0] -
                                        template.neutral[0])


def test_the_mouth_weights_cover_the_lips_and_jaw_only(template):
    w = AR.mouth_weights(template)
    assert w.dtype == np.float32 and w.shape == (len(template.neutral),) and w.min() >= 0 and w.max() == 1
    assert np.all(w[template.lip] > 0.5)
    assert np.all(w[template.upper_face] == 0)


def test_the_export_carries_the_gain_and_its_golden_run_replays(gained):
    m = read_manifest(gained)
    assert m["schema_version"] == 4 and m["articulation"]["gain"] == GAIN.gain
    assert m["articulation"]["dead_zone"] == GAIN.dead_zone and AR.WEIGHTS_FILE in m["files"]
    np.testing.assert_allclose(*replay_golden_stream(gained), atol=1e-5)


def test_the_gain_changes_the_emitted_mouth_and_never_the_history(plain, gained):
    a = run_stream(OnnxRuntime(plain, threads=1), audio(), noise=gaussian_noise(5), record=True)
    b = run_stream(OnnxRuntime(gained, threads=1), audio(), noise=gaussian_noise(5), record=True)
    for sa, sb in zip(a.steps, b.steps):  # the policy observes exactly the same states
        assert np.array_equal(sa["states"], sb["states"])
    w = np.fromfile(gained / AR.WEIGHTS_FILE, "<f4")
    diff = np.abs(a.frames - b.frames).max(axis=(0, 2))
    assert diff[w > 0].max() > 1e-5  # the mouth moved further
    assert diff[w == 0].max() == 0.0  # nothing else changed
    ra = np.linalg.norm(a.frames - a.frames[0], axis=-1)[:, w == 1]
    rb = np.linalg.norm(b.frames - b.frames[0], axis=-1)[:, w == 1]
    assert rb.max() > ra.max()


def test_a_gain_can_be_set_or_switched_off_for_an_evaluation(plain, gained, template):
    rt = OnnxRuntime(gained, threads=1)
    assert loop_of(rt)["articulation"] == [GAIN.gain, GAIN.dead_zone]
    off = with_articulation(rt, template, 1.0)
    assert loop_of(off)["articulation"] is None
    plain_rt = OnnxRuntime(plain, threads=1)
    np.testing.assert_array_equal(run_stream(off, audio(), noise=gaussian_noise(2)).frames,
                                  run_stream(plain_rt, audio(), noise=gaussian_noise(2)).frames)
    # A model without a gain of its own gets the template's mouth weights and the default dead zone.
    on = with_articulation(plain_rt, template, 2.0)
    assert loop_of(on)["articulation"] == [2.0, AR.DEFAULT_DEAD_ZONE]
    np.testing.assert_array_equal(on.articulation_weights, AR.mouth_weights(template))


def test_articulate_adds_the_gain_to_an_exported_folder(plain, tmp_path):
    before = {p.name: p.read_bytes() for p in plain.rglob("*") if p.is_file()}
    out = tmp_path / "articulated"
    assert main(["articulate", str(plain), "--articulation", "1.5", "0.3", "--out", str(out),
                 "--chosen", "a test"]) == 0
    m, src = read_manifest(out), read_manifest(plain)
    assert m["schema_version"] == 4 and m["articulation"]["gain"] == 1.5 and m["articulation"]["dead_zone"] == 0.0003
    assert m["articulation"]["method"].startswith("a test")
    for g in ("audio_encoder", "perception", "denoiser", "closure"):
        assert m["files"][m["graphs"][g]["file"]] == src["files"][src["graphs"][g]["file"]]
    assert {p.name: p.read_bytes() for p in plain.rglob("*") if p.is_file()} == before
    # The rewritten golden run is the gained loop's: it replays through the new folder.
    np.testing.assert_allclose(*replay_golden_stream(out), atol=1e-5)
    with pytest.raises(SystemExit, match="already has an articulation gain"):
        main(["articulate", str(out), "--articulation", "1.2", "1", "--out", str(tmp_path / "again")])
    with pytest.raises(SystemExit, match="the model folder itself"):
        main(["articulate", str(plain), "--articulation", "1.2", "1", "--out", str(plain)])
    with pytest.raises(SystemExit, match=r"gain must be a finite number in \(0, 4\]"):
        main(["articulate", str(plain), "--articulation", "9", "1", "--out", str(tmp_path / "loud")])
    assert not (tmp_path / "loud").exists() and not (tmp_path / "again").exists()


def broken_copy(folder, tmp_path, edit):
    dst = tmp_path / "broken"
    shutil.copytree(folder, dst)
    m = json.loads((dst / "manifest.json").read_text())
    edit(m, dst)
    m["files"] = folder_hashes(dst)
    (dst / "manifest.json").write_text(json.dumps(m))
    return dst


@pytest.mark.parametrize("edit, message", [
    (lambda m, d: m["articulation"].update(gain=0), "articulation.gain is 0.0, expected a value > 0"),
    (lambda m, d: m["articulation"].update(gain=5), r"articulation.gain is 5.0, expected a value in \(0, 4\]"),
    (lambda m, d: m["articulation"].update(gain="1.5"), "articulation.gain is a string"),
    (lambda m, d: m["articulation"].update(dead_zone=-0.001), "articulation.dead_zone is -0.001, expected a value >= 0"),
    (lambda m, d: m["articulation"]["weights"].update(shape=[7]), r"articulation.weights.shape is \[7\], expected \[\d+\]"),
    (lambda m, d: m["articulation"]["weights"].update(dtype="float16"), "articulation.weights.dtype is 'float16'"),
    (lambda m, d: m["articulation"]["weights"].update(file="../x.bin"), "articulation.weights.file is '../x.bin'"),
    (lambda m, d: m["articulation"].pop("weights"), "field articulation.weights.file is missing"),
])
def test_broken_articulation_fields_are_refused_by_name(gained, tmp_path, edit, message):
    with pytest.raises(ManifestError, match=message):
        read_manifest(broken_copy(gained, tmp_path, edit))


def test_broken_weights_files_are_refused(gained, tmp_path):
    def short(m, d):
        (d / AR.WEIGHTS_FILE).write_bytes(b"\0" * 12)

    with pytest.raises(ManifestError, match=r"articulation.bin: 12 bytes, expected \d+"):
        OnnxRuntime(broken_copy(gained, tmp_path / "a", short), threads=1)

    def outside(m, d):
        w = np.fromfile(d / AR.WEIGHTS_FILE, "<f4")
        w[17] = 1.5
        AR.write_weights(d / AR.WEIGHTS_FILE, w)

    with pytest.raises(ManifestError, match=r"the weight of vertex 17 is 1.5, expected a number in \[0, 1\]"):
        OnnxRuntime(broken_copy(gained, tmp_path / "b", outside), threads=1)


def test_an_older_schema_never_runs_a_gain_and_a_newer_one_is_refused(gained, tmp_path):
    m = read_manifest(gained)
    old = json.loads(json.dumps(m))
    old["schema_version"] = 3  # a schema-3 reader would ignore the block: so does this one
    assert Contract.from_manifest(old).articulation is None
    assert Contract.from_manifest(m).articulation == GAIN

    def newer(m, d):
        m["schema_version"] = 5

    with pytest.raises(ManifestError, match="schema_version 5, this code reads 1, 2, 3 and 4"):
        read_manifest(broken_copy(gained, tmp_path, newer))
