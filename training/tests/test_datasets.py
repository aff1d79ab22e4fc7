"""Every loader behind the one Dataset interface, the restricted unpickler, augmentation."""
from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from facepolicy.datasets import DatasetError, FaceDataset, Sequence, augment, open_dataset
from facepolicy.datasets.augment import AugmentConfig, change_speed, pad_with_silence
from facepolicy.datasets.restricted_pickle import RefusedPickle, load_pickle

VOCA_TRAIN, VOCA_VAL, VOCA_TEST = "FaceTalk_170728_03272_TA", "FaceTalk_170811_03275_TA", "FaceTalk_170809_00138_TA"


def make_faceformer(root: Path, kind: str, frames: int = 24, sr: int = 22000, py2_pickle: bool = False):
    """A tiny dataset in the FaceFormer/CodeTalker release layout."""
    n, fps_capture = (5023, 60) if kind == "vocaset" else (23370, 25)
    subjects = [VOCA_TRAIN, VOCA_VAL, VOCA_TEST] if kind == "vocaset" else ["F2", "F1", "M6"]
    (root / "wav").mkdir(parents=True)
    (root / "vertices_npy").mkdir()
    rng = np.random.default_rng(0)
    templates = {}
    for k, subj in enumerate(subjects):
        tpl = rng.normal(0, 0.05, (n, 3)).astype(np.float64)
        templates[subj] = tpl
        for sent in (1, 2):
            stem = f"{subj}_sentence{sent:02d}" if kind == "vocaset" else f"{subj}_e{sent:02d}"
            t = np.arange(frames)[:, None, None]
            verts = tpl[None] + 0.001 * np.sin(t / 3.0 + k) * (np.arange(n)[None, :, None] % 7 == 0)
            np.save(root / "vertices_npy" / f"{stem}.npy", verts.reshape(frames, n * 3).astype(np.float64))
            dur = frames / fps_capture
            sf.write(root / "wav" / f"{stem}.wav", 0.1 * np.sin(np.arange(int(dur * sr)) * 0.05), sr)
    with open(root / "templates.pkl", "wb") as f:
        pickle.dump(templates, f, protocol=2 if py2_pickle else pickle.HIGHEST_PROTOCOL)
    return templates


@pytest.mark.parametrize("kind", ["vocaset", "biwi"])
def test_faceformer_layout_loads(tmp_path, kind):
    templates = make_faceformer(tmp_path, kind)
    ds = open_dataset(tmp_path)  # auto-detected from the template vertex count
    assert isinstance(ds, FaceDataset)
    n = 5023 if kind == "vocaset" else 23370
    assert ds.template.shape == (n, 3) and ds.sample_rate == 16000
    assert ds.fps == (30.0 if kind == "vocaset" else 25.0)
    train, val, test = ds.ids("train"), ds.ids("val"), ds.ids("test")
    assert len(train) == len(val) == len(test) == 2
    speakers = [{ds[i].speaker for i in ids} for ids in (train, val, test)]
    assert all(len(s) == 1 for s in speakers) and len(set.union(*speakers)) == 3
    s = ds[train[0]]
    assert isinstance(s, Sequence) and s.vertices.dtype == np.float32 and s.audio.dtype == np.float32
    if kind == "vocaset":
        assert s.vertices.shape == (12, n, 3)  # 24 frames at 60 fps -> 12 at 30 fps, by [::2]
        raw = np.load(tmp_path / "vertices_npy" / f"{train[0]}.npy").reshape(24, n, 3)
        np.testing.assert_allclose(s.vertices, raw[::2], atol=1e-6)
    else:
        assert s.vertices.shape == (24, n, 3)
    assert abs(len(s.audio) / 16000 - s.vertices.shape[0] / ds.fps) < 0.01  # resampled to 16 kHz
    np.testing.assert_allclose(ds.template, np.mean(list(templates.values()), axis=0), atol=1e-6)
    assert len(ds.lip) > 0 and len(ds.upper_face) > 0


def test_region_files_are_used_when_present(tmp_path):
    make_faceformer(tmp_path, "vocaset")
    (tmp_path / "regions").mkdir()
    (tmp_path / "regions" / "lve.txt").write_text("1 2 3\n4")
    (tmp_path / "regions" / "fdd.txt").write_text("10, 11")
    ds = open_dataset(tmp_path, "vocaset")
    assert ds.lip.tolist() == [1, 2, 3, 4] and ds.upper_face.tolist() == [10, 11]
    (tmp_path / "regions" / "fdd.txt").write_text("99999")
    with pytest.raises(DatasetError, match="fdd.txt"):
        open_dataset(tmp_path, "vocaset")


def test_python2_style_pickle_loads(tmp_path):
    make_faceformer(tmp_path, "vocaset", py2_pickle=True)
    assert open_dataset(tmp_path).template.shape == (5023, 3)


def test_missing_or_unpaired_files_are_named(tmp_path):
    make_faceformer(tmp_path, "vocaset")
    victim = tmp_path / "wav" / f"{VOCA_VAL}_sentence02.wav"
    os.remove(victim)
    with pytest.raises(DatasetError, match=f"vertices without wav: .*{VOCA_VAL}_sentence02.npy"):
        open_dataset(tmp_path)
    os.remove(tmp_path / "templates.pkl")
    with pytest.raises(DatasetError, match="templates.pkl"):
        open_dataset(tmp_path, "vocaset")


def test_bad_vertices_are_named(tmp_path):
    make_faceformer(tmp_path, "vocaset")
    ds = open_dataset(tmp_path)
    sid = ds.ids("train")[0]
    path = tmp_path / "vertices_npy" / f"{sid}.npy"
    v = np.load(path)
    v[3, 7] = np.nan
    np.save(path, v)
    with pytest.raises(DatasetError, match=rf"{sid}\.npy: NaN or inf vertices \(first at frame 3\)"):
        ds[sid]
    np.save(path, np.zeros((5, 100 * 3)))
    with pytest.raises(DatasetError, match=rf"{sid}\.npy: shape"):
        ds[sid]


def test_wrong_template_vertex_count_is_named(tmp_path):
    make_faceformer(tmp_path, "vocaset")
    with open(tmp_path / "templates.pkl", "wb") as f:
        pickle.dump({VOCA_TRAIN: np.zeros((100, 3))}, f)
    with pytest.raises(DatasetError, match="templates.pkl.*100"):
        open_dataset(tmp_path)
    with pytest.raises(DatasetError, match="templates.pkl.*100 vertices"):
        open_dataset(tmp_path, "vocaset")


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned > /tmp/facepolicy-pwned",))


class _EvalEvil:
    def __reduce__(self):
        return (eval, ("__import__('os').getcwd()",))


@pytest.mark.parametrize("payload", [_Evil(), _EvalEvil(), {"subject": _Evil()}], ids=["os.system", "eval", "nested"])
def test_malicious_pickle_is_refused(tmp_path, payload):
    marker = Path("/tmp/facepolicy-pwned")
    marker.unlink(missing_ok=True)
    path = tmp_path / "templates.pkl"
    with open(path, "wb") as f:
        pickle.dump(payload, f)
    with pytest.raises(RefusedPickle, match=r"templates\.pkl: refusing to load global (posix\.system|builtins\.eval)"):
        load_pickle(path)
    assert not marker.exists()
    # The same refusal through the dataset loader.
    (tmp_path / "wav").mkdir()
    (tmp_path / "vertices_npy").mkdir()
    with pytest.raises(RefusedPickle):
        open_dataset(tmp_path, "vocaset")


def test_restricted_unpickler_admits_arrays_and_containers(tmp_path):
    data = {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "b": [1, 2.5, "x", (3, 4)], "c": np.float64(2.0)}
    path = tmp_path / "ok.pkl"
    path.write_bytes(pickle.dumps(data))
    out = load_pickle(path)
    np.testing.assert_array_equal(out["a"], data["a"])
    assert out["b"] == data["b"] and out["c"] == 2.0
    path.write_bytes(b"not a pickle")
    with pytest.raises(pickle.UnpicklingError, match="ok.pkl"):
        load_pickle(path)


def test_unknown_folder_is_explained(tmp_path):
    with pytest.raises(DatasetError, match="not a dataset folder"):
        open_dataset(tmp_path)
    with pytest.raises(DatasetError, match="does not exist"):
        open_dataset(tmp_path / "nope")


def _sequence(T=60, V=50, sr=16000, fps=30.0):
    rng = np.random.default_rng(1)
    t = np.arange(T, dtype=np.float32)[:, None, None]
    vertices = (np.zeros((T, V, 3)) + t * np.ones((1, V, 3)) * 1e-3).astype(np.float32)
    audio = (0.3 * np.sin(np.arange(int(T / fps * sr)) * 2 * np.pi * 220 / sr) + 0.01 * rng.standard_normal(int(T / fps * sr))).astype(np.float32)
    phones = [(0.0, 1.0, "a"), (1.0, 2.0, "")]
    return Sequence("x", "spk", "en", audio, vertices, phones, np.arange(T, dtype=np.int64) % 15)


def test_speed_change_retimes_audio_face_phones_and_visemes():
    s = _sequence()
    fast = change_speed(s, 1.25, 16000, 30.0)
    assert len(fast.vertices) == 48 and abs(len(fast.audio) - len(s.audio) / 1.25) < 2
    # The face track is the same motion, sampled faster: frame j shows old frame 1.25 j.
    np.testing.assert_allclose(fast.vertices[:, 0, 0], np.arange(48) * 1.25e-3, atol=1e-6)
    assert fast.phones[0] == (0.0, 0.8, "a") and len(fast.viseme_ids) == 48
    slow = change_speed(s, 0.8, 16000, 30.0)
    assert len(slow.vertices) == 75 and abs(len(slow.audio) / 16000 - 75 / 30) < 0.01


def test_augment_is_deterministic_finite_and_keeps_audio_and_face_in_step():
    s = _sequence()
    a = augment(s, np.random.default_rng(3))
    b = augment(s, np.random.default_rng(3))
    np.testing.assert_array_equal(a.audio, b.audio)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    outs = [augment(s, np.random.default_rng(k)) for k in range(20)]
    for o in outs:
        assert np.all(np.isfinite(o.audio)) and np.abs(o.audio).max() <= 1.0
        assert abs(len(o.audio) / 16000 - len(o.vertices) / 30.0) < 1.5 / 30
    assert len({len(o.vertices) for o in outs}) > 1  # some were speed-changed
    assert len({round(float(np.std(o.audio)), 4) for o in outs}) > 10  # gain/noise really vary
    loud = augment(s, np.random.default_rng(0), AugmentConfig(p_speed=0, p_reverb=0, p_bandlimit=0, p_noise=1.0,
                                                               snr_db_range=(10.0, 10.0), p_gain=0))
    noise = loud.audio - s.audio
    snr = 10 * np.log10(np.mean(s.audio ** 2) / np.mean(noise ** 2))
    assert 8.0 < snr < 12.0


def test_silence_padding_rests_the_face_in_silence_and_keeps_speech_in_step():
    s = _sequence()
    rest = np.full(s.vertices.shape[1:], -0.01, np.float32)
    sides = set()
    for k in range(12):
        p = pad_with_silence(s, np.random.default_rng(k), rest, seconds_range=(0.5, 1.0))
        # The original phones start with "a"; a leading pad puts a silence phone before it.
        lead_s = p.phones[0][1] if p.phones[0][2] == "" else 0.0
        lead, lead_frames = int(round(lead_s * 16000)), int(round(lead_s * 30))
        trail_frames = len(p.vertices) - len(s.vertices) - lead_frames
        sides.add((lead_frames > 0, trail_frames > 0))
        assert abs(len(p.audio) / 16000 * 30 - len(p.vertices)) < 1.0
        # The speech and its face are untouched, shifted by the same lead.
        np.testing.assert_array_equal(p.audio[lead:lead + len(s.audio)], s.audio)
        np.testing.assert_array_equal(p.vertices[lead_frames:lead_frames + len(s.vertices)], s.vertices)
        assert not p.audio[:lead].any() and not p.audio[lead + len(s.audio):].any()
        assert p.phones[1 if lead_frames else 0] == (pytest.approx(lead_s), pytest.approx(lead_s + 1.0), "a")
        assert not p.viseme_ids[:lead_frames].any() and not p.viseme_ids[lead_frames + len(s.vertices):].any()
        # Half a second from the speech the face is at rest; next to it, it is the speech's edge frame.
        if lead_frames:
            np.testing.assert_allclose(p.vertices[0], rest)
            assert np.abs(p.vertices[lead_frames - 1] - s.vertices[0]).max() < np.abs(rest - s.vertices[0]).max() / 2
        if trail_frames:
            np.testing.assert_allclose(p.vertices[-1], rest)
            assert np.abs(np.diff(p.vertices[-trail_frames - 1:], axis=0)).max() < np.abs(rest - s.vertices[-1]).max() / 2
    assert sides == {(True, False), (False, True), (True, True)}
    with pytest.raises(ValueError, match="rest pose"):
        pad_with_silence(s, np.random.default_rng(0), rest[:3])


def test_generated_corpus_loads_through_the_interface(tmp_path):
    from facepolicy.corpus.generate import generate

    generate(tmp_path / "c", "tiny", seed=0, workers=1, progress=False)
    ds = open_dataset(tmp_path / "c")
    assert isinstance(ds, FaceDataset) and ds.fps == 30.0 and ds.sample_rate == 16000
    assert ds.template.shape == (2694, 3) and len(ds.lip) and len(ds.upper_face)
    ids = {split: ds.ids(split) for split in ("train", "val", "test")}
    assert all(ids.values())
    speakers = {split: {ds[i].speaker for i in v} for split, v in ids.items()}
    assert not (speakers["train"] & speakers["val"]) and not (speakers["train"] & speakers["test"])
    s = ds[ids["train"][0]]
    T = s.vertices.shape[0]
    assert s.vertices.shape == (T, 2694, 3) and s.viseme_ids.shape == (T,)
    assert abs(len(s.audio) / 16000 * 30 - T) <= 1
    assert s.phones and s.phones[-1][1] == pytest.approx(len(s.audio) / 16000, abs=0.05)
    assert np.abs(s.vertices - ds.template).max() > 0.003  # the face moves
    # Broken files are named, not skipped.
    track = tmp_path / "c" / "tracks" / f"{ids['val'][0]}.npz"
    z = dict(np.load(track))
    z["weights"][2, 5] = np.nan
    np.savez(track, **z)
    with pytest.raises(DatasetError, match=r"\.npz: weights contain NaN"):
        ds[ids["val"][0]]
    os.remove(tmp_path / "c" / "wav" / f"{ids['test'][0]}.wav")
    with pytest.raises(DatasetError, match=r"\.wav: audio missing"):
        ds[ids["test"][0]]
    with pytest.raises(ValueError, match="unknown split"):
        ds.ids("training")


def test_real_recorded_words_for_checking_lip_sync():
    from facepolicy.datasets.realwords import DEFAULT_ROOT

    if not DEFAULT_ROOT.is_dir():
        pytest.skip("Debian package ktuberling-data is not installed")
    ds = open_dataset(DEFAULT_ROOT)
    assert isinstance(ds, FaceDataset) and ds.ids("train") == [] and len(ds.ids("test")) >= 50
    s = ds["pizzeria_pepperoni"]
    assert [p for _, _, p in s.phones if p][:3] == ["p", "ɛ", "p"]
    assert abs(len(s.audio) / 16000 * 30 - len(s.vertices)) <= 1
    # The real /p/ onsets are where the recording gets loud, and the face is closed there.
    first_p = next(a for a, _, p in s.phones if p == "p")
    onset = np.flatnonzero(np.abs(s.audio) > 0.1 * np.abs(s.audio).max())[0] / 16000
    assert abs(first_p - onset) < 0.12
    assert s.viseme_ids[int(first_p * 30) + 1] == 1  # PP
