"""The real-voice check (policy/real_voice.py): its closure detector finds closures that are there
and only those, its listening conditions are what they claim, and it runs end to end on real
recorded words with the shipped model, from the ONNX folder and from a checkpoint."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from facepolicy.evaluate import conditions as C
from facepolicy.evaluate import lip_gap as G
from facepolicy.evaluate import real_voice as rv

MODEL = Path(__file__).resolve().parents[2] / "models" / "default"
WORDS = Path("/usr/share/ktuberling/sounds/en")
FPS = 30.0


def open_track(n=40, mm=8.0):
    return np.full(n, mm)


def test_closure_detector_catches_a_closure_within_two_frames_and_nothing_else():
    gap = open_track()
    gap[12:14] = 0.2  # lips closed for two frames
    assert G.closure_caught(gap, np.array([12, 13]))
    assert G.closure_caught(gap, np.array([9, 10]))  # the closure starts 2 frames after the phone
    assert not G.closure_caught(gap, np.array([8, 9]))  # 3 frames: too late
    assert not G.closure_caught(gap, np.array([25, 26]))  # open all around
    # Nearly closed is not closed: 1.5 mm is a visible gap.
    half = open_track()
    half[12:14] = 1.5
    assert not G.closure_caught(half, np.array([12, 13]))
    assert G.closure_caught(half, np.array([12, 13]), threshold_mm=2.0)


def test_false_closures_count_only_closures_away_from_bilabials_and_pauses():
    gap = open_track()
    gap[5:7] = 0.0  # at a /b/ (allowed)
    gap[20] = 0.5  # mid-word, away from any bilabial: a false closure
    gap[30:33] = 0.0  # in a pause (allowed)
    allowed = np.zeros(len(gap), bool)
    allowed[3:9] = True
    allowed[29:35] = True
    assert G.closed_runs(gap) == [(5, 7), (20, 21), (30, 33)]
    assert G.false_closures(gap, allowed, FPS) == 1
    assert G.false_closures(open_track(), allowed, FPS) == 0


def test_word_measures_on_a_synthetic_word():
    # /b a b a/ at 30 fps: lips closed at both /b/, open on the vowels.
    phones = [(0.0, 0.1, ""), (0.1, 0.2, "b"), (0.2, 0.5, "ɑ"), (0.5, 0.6, "b"), (0.6, 0.9, "ɑ"), (0.9, 1.0, "")]
    ref = open_track(30, 9.0)
    ref[:6], ref[14:19], ref[27:] = 0.0, 0.0, 0.0
    m = G.word_measures(ref, ref, phones, FPS)
    assert m["bilabials"] == [True, True] and m["medial"] == [False, True]
    assert m["false_closures"] == 0 and m["gap_r"] == pytest.approx(1.0)
    assert np.median(m["vowel_gap"]) == 9.0
    # A mouth that never closes misses both; one that closes on the vowel gets a false closure.
    never = G.word_measures(open_track(30, 5.0), ref, phones, FPS)
    assert never["bilabials"] == [False, False] and never["false_closures"] == 0
    wrong = open_track(30, 9.0)
    wrong[10] = 0.0
    assert G.word_measures(wrong, ref, phones, FPS)["false_closures"] == 1


def test_listening_conditions_have_their_levels_and_bands():
    rng = np.random.default_rng(0)
    sr = 16000
    for make in (C.white_noise, C.pink_noise):
        x = make(4 * sr, -35.0, rng)
        assert 20 * np.log10(np.sqrt(np.mean(x.astype(np.float64) ** 2))) == pytest.approx(-35.0, abs=0.3)
    spec = np.abs(np.fft.rfft(C.pink_noise(4 * sr, -35.0, rng))) ** 2
    f = np.fft.rfftfreq(4 * sr, 1 / sr)
    # 1/f: each octave holds the same power, so 100-200 Hz has as much as 3.2-6.4 kHz.
    low, high = spec[(f >= 100) & (f < 200)].sum(), spec[(f >= 3200) & (f < 6400)].sum()
    assert 0.7 < low / high < 1.4
    t = np.arange(2 * sr) / sr
    hum, voice = 0.3 * np.sin(2 * np.pi * 40 * t), 0.3 * np.sin(2 * np.pi * 1000 * t)
    level = lambda x: 20 * np.log10(np.sqrt(np.mean(x[sr // 2:-sr // 2] ** 2)))
    mic_voice = C.laptop_mic(voice.astype(np.float32), sr, rng)
    assert len(mic_voice) == len(voice)
    assert level(mic_voice) - level(voice) == pytest.approx(-12.0, abs=0.5)  # gain; the noise is 25 dB down
    assert level(C.laptop_mic(hum.astype(np.float32), sr, rng)) - level(hum) < -30  # below the band
    with pytest.raises(rv.RealVoiceError, match="digital silence"):
        C.laptop_mic(np.zeros(sr, np.float32), sr, rng)


def shipped_model():
    m = MODEL / "manifest.json"
    if not m.is_file() or not json.loads(m.read_text()).get("trained"):
        pytest.skip("models/default is not a trained export")
    if not WORDS.is_dir():
        pytest.skip("Debian package ktuberling-data is not installed")


WORDS_UNDER_TEST = ["pizzeria_pepperoni", "moon_hotel", "umbrella"]  # medial p, no bilabial, medial m b


def finite(d):
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in d.values() if not isinstance(v, str))


def test_check_runs_end_to_end_on_real_words_with_the_shipped_model(tmp_path):
    shipped_model()
    figure = tmp_path / "gap.png"
    r = rv.real_voice_check(MODEL, only=WORDS_UNDER_TEST, conditions=["silence", "pink -35 dBFS"], figure=figure)
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from facepolicy.contract.manifest import Contract, read_manifest

    assert r["kind"] == "onnx" and r["words"] == 3 and r["ddim_steps"] == Contract.from_manifest(read_manifest(MODEL)).ddim_steps
    res = r["results"]
    assert set(res) == {"model", "heuristic", "static", "reference"}
    for m in ("model", "heuristic", "static"):
        for c in ("silence", "pink -35 dBFS"):
            assert finite(res[m][c]), (m, c, res[m][c])
            assert res[m][c]["bilabials"] == 4 and res[m][c]["medial_bilabials"] == 3
    # The references behave as their definitions say: the rules close on every p b m and open
    # on vowels; the static face is always "closed", never open, never away from rest.
    ref, static = res["reference"]["clean"], res["static"]["silence"]
    assert ref["caught_pct"] == 100.0 and ref["vowel_gap_mm"] > 5.0 and ref["gap_r"] == pytest.approx(1.0)
    assert static["caught_pct"] == 100.0 and static["vowel_gap_mm"] == 0.0 and static["rest_offset_max_mm"] == 0.0
    # The shipped model's mouth moves with the real speech: wider on the vowels than it holds it in
    # the silence after, the gap following the reference's, and in silence within a few
    # millimetres of rest. (On these 3 words: vowels 4.8 mm, silence 2.2 mm, r 0.43, rest 2.8 mm;
    # the verdicts over all 72 words are in docs/results.md.)
    model = res["model"]["silence"]
    assert model["vowel_gap_mm"] > 1.0 + model["rest_gap_p50_mm"]
    assert model["gap_r"] > 0.25
    assert 0.0 < model["rest_offset_p50_mm"] < 6.0
    dyn = r["silence_dynamics"]
    assert finite(dyn) and dyn["push_p50_mm"] > 0 and dyn["pull_p50_mm"] > 0
    # Reproducible: the same seed gives the same numbers.
    again = rv.real_voice_check(MODEL, only=WORDS_UNDER_TEST[:1], conditions=["pink -35 dBFS"], baselines=False)
    once = rv.real_voice_check(MODEL, only=WORDS_UNDER_TEST[:1], conditions=["pink -35 dBFS"], baselines=False)
    assert again["results"] == once["results"]


def test_check_accepts_a_checkpoint_and_refuses_bad_input(tmp_path):
    shipped_model()
    torch = pytest.importorskip("torch")
    from facepolicy.model.checkpoint import save_checkpoint
    from facepolicy.model.config import ModelConfig
    from facepolicy.model.face_policy import FacePolicy
    from facepolicy.template import load_template

    template = load_template(MODEL)
    cfg = ModelConfig(vertex_count=len(template.neutral), audio_channels=32, audio_dim=16, state_dim=16,
                      gru_hidden=16, action_proj=16, down_dims=(32, 32), n_groups=4, cond_dim=32,
                      step_embed_dim=16, train_timesteps=20, ddim_steps=2)
    torch.manual_seed(0)
    model = FacePolicy(cfg, template.neutral)
    save_checkpoint(tmp_path / "last.pt", {"config": cfg.to_dict(), "model": model.state_dict()})
    r = rv.real_voice_check(tmp_path / "last.pt", only=["pizzeria_pepperoni"], conditions=["silence"], baselines=False)
    assert r["kind"] == "checkpoint" and set(r["results"]) == {"model"} and finite(r["results"]["model"]["silence"])

    with pytest.raises(rv.RealVoiceError, match="nothing to draw"):
        rv.gap_figure(tmp_path / "empty.png", {}, {}, FPS)
    with pytest.raises(rv.RealVoiceError, match="unknown conditions"):
        rv.real_voice_check(MODEL, conditions=["underwater"])
    with pytest.raises(rv.RealVoiceError, match="no recordings named"):
        rv.real_voice_check(MODEL, only=["pizzeria_anchovies"])
    with pytest.raises(rv.RealVoiceError, match="neither an exported model folder nor a checkpoint"):
        rv.real_voice_check(tmp_path / "missing")
    other = tmp_path / "other.pt"
    moved = FacePolicy(cfg, template.neutral + 0.01)
    save_checkpoint(other, {"config": cfg.to_dict(), "model": moved.state_dict()})
    with pytest.raises(rv.RealVoiceError, match="its template is not the head"):
        rv.real_voice_check(other, only=["ball"], conditions=["silence"])


def test_real_words_need_a_template_to_animate_their_reference_on(tmp_path):
    if not WORDS.is_dir():
        pytest.skip("Debian package ktuberling-data is not installed")
    from facepolicy.datasets.base import DatasetError
    from facepolicy.datasets.realwords import RealWordsDataset

    with pytest.raises(DatasetError, match=r"no template\.glb \+ regions\.json .* pass template_dir="):
        RealWordsDataset(WORDS, template_dir=tmp_path)
    ds = RealWordsDataset(WORDS, template_dir=MODEL)  # a model folder holds its head
    assert ds.template.shape == (2694, 3)


def test_cli_writes_the_numbers_as_json(tmp_path, capsys):
    shipped_model()
    from facepolicy.cli import main

    out = tmp_path / "real.json"
    assert main(["realvoice", "--model", str(MODEL), "--limit", "1", "--conditions", "silence", "--no-baselines",
                 "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    model = r["results"]["model"]["silence"]
    assert r["words"] == 1 and "| 3DFacePolicy | silence |" in capsys.readouterr().out
    # "ball" has one word-initial /b/ and no mid-word one: that number is undefined, not 0 or NaN.
    assert model["bilabials"] == 1 and model["medial_bilabials"] == 0 and model["medial_caught_pct"] is None
    assert finite({k: v for k, v in model.items() if not k.startswith("medial_")})
