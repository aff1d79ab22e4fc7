"""The continuous-speech check (evaluate/continuous.py, `facepolicy realvoice --corpus`): on a
two-language mini corpus written here, the rule reference scored as a model catches every /p b m/
and keeps its own vowel opening, the static template is closed everywhere and never opens, closures
next to a pause are not counted as inside speech, the sample is seeded per language, and bad input
(no corpus, an unknown split, a language without held-out speakers) is a one-line error."""
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from facepolicy.evaluate import continuous as C
from facepolicy.evaluate.conditions import RealVoiceError

MODEL = Path(__file__).resolve().parents[2] / "models" / "default"
SR, FPS = 16000, 30.0
# 4 bilabials: m and the last m between vowels (inside speech); p before a pause and b after it (not).
PHONES = [(0.0, 0.25, ""), (0.25, 0.4, "a"), (0.4, 0.5, "m"), (0.5, 0.7, "a"), (0.7, 0.8, "p"), (0.8, 0.95, ""),
          (0.95, 1.05, "b"), (1.05, 1.25, "i"), (1.25, 1.35, "m"), (1.35, 1.55, "a"), (1.55, 1.8, "")]
# speaker -> (language, split, utterances)
SPEAKERS = {"en-a": ("en-us", "test", 3), "en-b": ("en-gb", "test", 2), "fr-a": ("fr", "test", 2),
            "fr-train": ("fr", "train", 2), "el-train": ("el", "train", 1)}


def voiced(seconds: float, phones, rng) -> np.ndarray:
    """A buzz with harmonics while a phone is spoken, digital silence in the pauses (-24 dBFS-ish)."""
    t = np.arange(int(seconds * SR)) / SR
    x = sum(np.sin(2 * np.pi * 140 * k * t) / k for k in range(1, 6)) * 0.05
    on = np.zeros(len(t), bool)
    for a, b, p in phones:
        if p:
            on[int(a * SR):int(b * SR)] = True
    return (x * on + 1e-4 * rng.standard_normal(len(t)) * on).astype(np.float32)


def write_corpus(root: Path) -> Path:
    """A facepolicy-corpus folder in the real corpus's layout, faces by the corpus's own rules."""
    from facepolicy.animation import SpeakerStyle, UpperFaceModel, animate
    from facepolicy.template import load_template

    (root / "template").mkdir(parents=True)
    for name in ("template.glb", "regions.json"):
        shutil.copyfile(MODEL / name, root / "template" / name)
    asset = load_template(root / "template")
    upper = UpperFaceModel.from_capture(asset.capture_weights, asset.capture_fps, FPS)
    rng = np.random.default_rng(0)
    voices, sequences = [], {}
    for spk, (lang, split, n) in SPEAKERS.items():
        voices.append({"id": spk, "language": lang, "split": split})
        for k in range(n):
            shift = 0.05 * k  # utterances differ a little in length
            phones = [(a + shift * (a > 0), b + shift, p) for a, b, p in PHONES]
            seconds = phones[-1][1]
            audio = voiced(seconds, phones, rng)
            weights, visemes = animate(phones, audio, SR, FPS, SpeakerStyle(), upper, np.random.default_rng(k))
            sid = f"{spk}/u{k}"
            for sub in ("wav", "tracks"):
                (root / sub / spk).mkdir(parents=True, exist_ok=True)
            sf.write(root / "wav" / f"{sid}.wav", audio, SR, subtype="FLOAT")
            np.savez(root / "tracks" / f"{sid}.npz", weights=weights.astype(np.float16), viseme_ids=visemes.astype(np.int8),
                     phone_start=np.array([p[0] for p in phones], np.float32),
                     phone_end=np.array([p[1] for p in phones], np.float32), phone=np.array([p[2] for p in phones]))
            sequences[sid] = {"voice": spk, "frames": len(weights), "samples": len(audio), "seconds": round(seconds, 3)}
    splits = {s: [v["id"] for v in voices if v["split"] == s] for s in ("train", "val", "test")}
    manifest = {"format": "facepolicy-corpus", "version": 1, "fps": FPS, "sample_rate": SR,
                "template": {"dir": "template", "head_vertex_count": len(asset.neutral)},
                "voices": voices, "splits": splits, "sequences": sequences}
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    if not (MODEL / "template.glb").is_file():
        pytest.skip("models/default has no template")
    return write_corpus(tmp_path_factory.mktemp("mini") / "corpus-mini")


def test_inside_speech_means_a_spoken_phone_on_both_sides():
    assert C.inside_speech(PHONES, FPS, 54) == [True, False, False, True]
    # A zero-length optional pause the aligner skipped is no pause.
    assert C.inside_speech([(0, 0.2, "a"), (0.2, 0.2, ""), (0.2, 0.3, "m"), (0.3, 0.5, "a")], FPS, 15) == [True]


def test_sample_is_seeded_per_language_and_skips_short_and_excluded_speakers(corpus):
    ds = C.open_corpus(corpus, "test")
    both = C.sample_utterances(ds, "test", None, 2, 0, 0.0, {})
    assert list(both) == ["en", "fr"] and all(len(v) == 2 for v in both.values())  # en-us and en-gb are "en"
    assert C.sample_utterances(ds, "test", ["fr"], 2, 0, 0.0, {}) == {"fr": both["fr"]}  # same with fewer languages
    assert all(i.startswith("fr-a/") for i in both["fr"])  # never a training speaker
    many = C.sample_utterances(ds, "test", ["en"], 10, 0, 0.0, {"en-b": "test"})["en"]
    assert many == ["en-a/u0", "en-a/u1", "en-a/u2"]
    assert C.sample_utterances(ds, "test", ["en"], 10, 0, 1.85, {})["en"] == ["en-a/u1", "en-a/u2", "en-b/u1"]


def test_rule_reference_scores_perfectly_and_the_static_face_never_opens(corpus):
    json_ok = lambda d: json.loads(json.dumps(d)) == d
    r = C.continuous_check(MODEL, corpus, per_language=5, min_seconds=0.0)
    assert json_ok(r) and set(r["languages"]) == {"en", "fr"}
    fr = r["languages"]["fr"]
    assert fr["speakers"] == ["fr-a"] and len(fr["ids"]) == 2
    for lang, d in r["languages"].items():
        res, n = d["results"], len(d["ids"])
        ref, static, model = res["reference"], res["static"], res["model"]
        assert ref["bilabials"] == 4 * n and ref["inside_bilabials"] == 2 * n
        assert ref["caught_pct"] == 100.0 and ref["inside_caught_pct"] == 100.0 and ref["false_per_10s"] == 0.0
        assert ref["vowel_ratio"] == 1.0 and ref["gap_r"] == pytest.approx(1.0) and ref["vowel_gap_mm"] > 5.0
        assert static["caught_pct"] == 100.0 and static["vowel_gap_mm"] == 0.0 and static["vowel_ratio"] == 0.0
        assert static["false_per_10s"] == 0.0 and static["gap_r"] == 0.0 and static["rest_offset_max_mm"] == 0.0
        assert ref["speech_s"] == pytest.approx(1.15 * n)  # the spoken phones, not the pauses
        for m in ("model", "heuristic"):
            assert all(v is None or math.isfinite(v) for v in res[m].values() if not isinstance(v, str))
            assert 0.0 <= res[m]["caught_pct"] <= 100.0 and res[m]["rest_offset_p50_mm"] >= 0.0
        # The loudness heuristic opens the jaw on the buzz and rests in the silence after it.
        assert res["heuristic"]["vowel_ratio"] > 0.2 and res["heuristic"]["rest_offset_p50_mm"] == 0.0
    assert r["all"]["reference"]["bilabials"] == 4 * 7  # en-a's 3, en-b's 2, fr-a's 2
    # Two runs with the same seed hear the same audio and draw the same diffusion noise.
    again = C.continuous_check(MODEL, corpus, languages=["fr"], per_language=5, min_seconds=0.0, baselines=False)
    assert again["languages"]["fr"]["results"]["model"] == fr["results"]["model"]


@pytest.mark.parametrize("args, message", [
    (dict(corpus="nowhere"), "no corpus here"),
    (dict(split="dev"), "unknown split 'dev'"),
    (dict(languages=["el"]), "no test utterances in language 'el'"),
    (dict(languages=["en"], min_seconds=30.0), "all shorter"),
])
def test_bad_input_is_a_one_line_error(corpus, args, message):
    with pytest.raises(RealVoiceError, match=message) as err:
        C.continuous_check(MODEL, args.pop("corpus", corpus), **args)
    assert "\n" not in str(err.value)


def test_command_line_prints_the_table_and_writes_json(corpus, tmp_path, capsys):
    from facepolicy.cli import main

    out = tmp_path / "r.json"
    assert main(["realvoice", "--model", str(MODEL), "--corpus", str(corpus), "--per-language", "1",
                 "--min-seconds", "0", "--languages", "fr", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| fr | model |" in text and "| fr | rule reference | 1 (1) | 4 (2 inside) | 100 % / 100 % |" in text
    drawn = C.sample_utterances(C.open_corpus(corpus, "test"), "test", ["fr"], 1, 0, 0.0, {})
    assert json.loads(out.read_text())["real"]["languages"]["fr"]["ids"] == drawn["fr"]
    with pytest.raises(SystemExit, match="no test utterances in language 'de'"):
        main(["realvoice", "--model", str(MODEL), "--corpus", str(corpus), "--languages", "de"])
    with pytest.raises(SystemExit, match="--limit belong to the word check"):
        main(["realvoice", "--model", str(MODEL), "--corpus", str(corpus), "--limit", "3"])
