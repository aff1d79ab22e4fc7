"""Corpus generation with the real engines: the tiny size end to end, determinism, splits,
manifest, missing engines, text coverage."""
from __future__ import annotations

import json
import unicodedata

import numpy as np
import pytest
import soundfile as sf
from facepolicy.corpus.generate import generate
from facepolicy.corpus.splits import assign_splits
from facepolicy.corpus.text import ENGLISH, OTHER, english_sentence
from facepolicy.corpus.voices import voice_plan
from facepolicy.speech.base import Voice
from facepolicy.speech.festival import FestivalEngine

REAL_BATCH = FestivalEngine.synthesize_many


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("corpus") / "tiny"
    manifest = generate(root, "tiny", seed=0, workers=2, progress=False)
    return root, manifest


def test_tiny_corpus_has_every_engine_and_a_complete_manifest(tiny):
    root, m = tiny
    assert m == json.loads((root / "manifest.json").read_text())
    assert m["format"] == "facepolicy-corpus" and m["fps"] == 30.0 and m["sample_rate"] == 16000
    assert set(m["engines"]) == {"espeak", "mbrola", "flite", "festival", "piper"}
    assert not m["unavailable"]
    assert m["counts"]["sequences"] == sum(n for _, n in voice_plan("tiny")) == len(m["sequences"])
    assert m["durations"]["total_hours"] > 0.01 and len(m["languages"]) >= 3
    for sid, meta in m["sequences"].items():
        audio, sr = sf.read(root / "wav" / f"{sid}.wav")
        assert sr == 16000 and len(audio) == meta["samples"]
        z = np.load(root / "tracks" / f"{sid}.npz")
        assert z["weights"].shape == (meta["frames"], 52) and abs(meta["frames"] - len(audio) / 16000 * 30) <= 1
        assert z["phone"].shape == z["phone_start"].shape == z["phone_end"].shape
    assert (root / "template" / "template.glb").is_file() and (root / "template" / "NOTICE").is_file()
    assert not list(root.parent.glob("*.partial"))


def test_splits_are_speaker_and_person_disjoint(tiny):
    _, m = tiny
    split_of = {v["id"]: v["split"] for v in m["voices"]}
    persons = {}
    for v in m["voices"]:
        persons.setdefault(v["person"], set()).add(v["split"])
    assert all(len(s) == 1 for s in persons.values())
    assert all(m["splits"][s] for s in ("train", "val", "test"))
    assert {v["engine"] for v in m["voices"] if v["split"] == "test"} >= {m["held_out_engine"]}
    assert all(split_of[v["id"]] == "test" for v in m["voices"] if v["engine"] == m["held_out_engine"])


def test_same_seed_same_corpus_regardless_of_workers(tiny, tmp_path):
    root, m = tiny
    again = generate(tmp_path / "again", "tiny", seed=0, workers=1, progress=False)
    assert again["sequences"] == m["sequences"] and again["splits"] == m["splits"]
    for sid in list(m["sequences"])[::3]:
        a, b = np.load(root / "tracks" / f"{sid}.npz"), np.load(tmp_path / "again" / "tracks" / f"{sid}.npz")
        np.testing.assert_array_equal(a["weights"], b["weights"])
        np.testing.assert_array_equal(sf.read(root / "wav" / f"{sid}.wav")[0], sf.read(tmp_path / "again" / "wav" / f"{sid}.wav")[0])
    other = generate(tmp_path / "other", "tiny", seed=1, workers=1, progress=False, engines={"espeak"})
    assert {k: v["text"] for k, v in other["sequences"].items()} != {k: v["text"] for k, v in m["sequences"].items() if k in other["sequences"]}


def test_missing_engine_is_reported_and_the_rest_continues(tmp_path, monkeypatch, capsys):
    from facepolicy.speech import base

    real = base.shutil.which
    monkeypatch.setattr(base.shutil, "which", lambda name: None if name == "flite" else real(name))
    m = generate(tmp_path / "c", "tiny", seed=0, workers=1, progress=False, engines={"espeak", "flite"})
    assert set(m["unavailable"]) == {"flite-slt", "flite-rms", "flite-awb"}
    assert all("Debian package flite" in msg for msg in m["unavailable"].values())
    assert "skipped voice flite-slt" in capsys.readouterr().err
    assert "flite" not in m["engines"] and m["counts"]["sequences"] > 0


def test_failed_utterance_is_recorded_not_silently_dropped(tmp_path, monkeypatch, capsys):
    from facepolicy.speech.base import SynthesisError
    from facepolicy.speech.flite import FliteEngine

    real = FliteEngine.synthesize

    def flaky(self, text, voice):
        if voice.name == "rms":
            raise SynthesisError("flite rms: no phones for this text")
        return real(self, text, voice)

    monkeypatch.setattr(FliteEngine, "synthesize", flaky)
    m = generate(tmp_path / "c", "tiny", seed=0, workers=1, progress=False, engines={"espeak", "flite"})
    assert set(m["failed"]) == {"flite-rms/0000", "flite-rms/0001"}
    assert "no phones" in m["failed"]["flite-rms/0000"]
    assert "utterance flite-rms/0000 left out" in capsys.readouterr().err
    assert not any(k.startswith("flite-rms/") for k in m["sequences"])
    assert any(k.startswith("flite-slt/") for k in m["sequences"])


def test_a_failing_batch_is_redone_one_by_one(tmp_path, monkeypatch):
    from facepolicy.speech.base import SynthesisError

    singles = []

    def flaky_batch(self, texts, voice):
        if len(texts) > 1:
            raise SynthesisError("festival: one utterance of the batch wrote no output")
        singles.append(texts[0])
        if len(singles) == 1:
            raise SynthesisError("festival: this text is unspeakable")
        return REAL_BATCH(self, texts, voice)

    monkeypatch.setattr(FestivalEngine, "synthesize_many", flaky_batch)
    m = generate(tmp_path / "c", "tiny", seed=0, workers=1, progress=False, engines={"festival"})
    assert len(singles) == 2 and set(m["failed"]) == {"festival-kal_diphone/0000"}
    assert list(m["sequences"]) == ["festival-kal_diphone/0001"]


def test_existing_output_is_not_overwritten(tiny):
    root, _ = tiny
    with pytest.raises(FileExistsError, match="--force"):
        generate(root, "tiny", progress=False)


def test_default_plan_is_big_and_varied():
    plan = voice_plan("default")
    voices = [v for v, _ in plan]
    assert len(voices) >= 30 and len({v.id for v in voices}) == len(voices)
    assert {v.engine for v in voices} == {"espeak", "mbrola", "flite", "festival", "piper"}
    assert len({v.language for v in voices if not v.language.startswith("en")}) >= 6
    assert len({v.language for v in voices if v.language.startswith("en")}) >= 6
    splits, held = assign_splits(voices, seed=0)
    assert held == "mbrola"
    assert {s for s in splits.values()} == {"train", "val", "test"}
    # Rotation: another seed holds out another engine.
    assert assign_splits(voices, seed=1)[1] != held


# Each language's phonemes as espeak-ng spells them; the shipped sentences must produce all.
INVENTORIES = {
    "en-US": "p b t d k ɡ tʃ dʒ f v θ ð s z ʃ ʒ h m n ŋ l ɹ w j i iː ɪ ɛ æ ɑː ɔ ɔː ʊ uː ʌ ə ɚ ɜː eɪ aɪ ɔɪ aʊ oʊ",
    "de": "p b t d k ɡ f v s z ʃ ç x h m n ŋ l j ts pf a ɑː eː ɛ ɛː iː ɪ oː ɔ uː ʊ y yː øː œ ə aɪ aʊ ɔø",
    "fr": "p b t d k ɡ f v s z ʃ ʒ m n ɲ l ʁ j w a e ɛ i o ɔ u y ø œ ə ɑ̃ ɛ̃ ɔ̃ œ̃",
    "es": "p b t d k ɡ f θ s x tʃ m n ɲ l ʎ r ɾ j w a e i o u β ð ɣ",
    "it": "p b t d k ɡ f v s z ʃ ts dz tʃ dʒ m n ɲ l ʎ r j w a e ɛ i o ɔ u",
    "pt-BR": "p b t d k ɡ f v s z ʃ ʒ m n ɲ l r x ɾ j w a e ɛ i o ɔ u ũ ɐ̃ tʃ dʒ",
    "nl": "p b t d k f v s z x ɣ h m n ŋ l r j ʋ ɑ aː ɛ eː ɪ i ɔ oː u y ɵ øː ə ɛɪ œy ʌʊ",
    "pl": "p b t d k ɡ f v s z ʃ ʒ ɕ ʑ x m n ɲ l r j w ts tʃ dʒ tɕ dʑ a ɛ i ɨ ɔ u ɔ̃",
    "ru": "p b t d k ɡ f v s z ʃ ʒ x m n ɭ r j ts tʃʲ ɕ a e i y o u ʌ ɪ",
}


@pytest.mark.parametrize("language", sorted(INVENTORIES))
def test_texts_cover_every_phoneme_of_each_language(language):
    from facepolicy.speech.espeak import EspeakEngine

    engine = EspeakEngine()
    texts = ENGLISH + [english_sentence(np.random.default_rng(k)) for k in range(40)] if language == "en-US" else OTHER[language]
    found = set()
    for t in texts:
        found |= {p for _, _, p in engine.synthesize(t, Voice("espeak", language, language, "x")).phones}
    wanted = {unicodedata.normalize("NFC", p) for p in INVENTORIES[language].split()}
    assert not wanted - found, f"{language}: no sentence produces {sorted(wanted - found)}"


def test_cli_tiny(tmp_path):
    from facepolicy.cli import main

    out = tmp_path / "cli"
    assert main(["corpus", "--size", "tiny", "--out", str(out), "--workers", "1", "--engines", "espeak,mbrola"]) == 0
    assert (out / "manifest.json").is_file()
    assert main(["corpus", "--size", "tiny", "--out", str(out)]) == 2
    assert main(["corpus", "--size", "tiny", "--out", str(out), "--force", "--engines", "espeak"]) == 0
    assert set(json.loads((out / "manifest.json").read_text())["engines"]) == {"espeak"}
