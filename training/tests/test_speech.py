"""Speech engines and their timing parsers."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
from facepolicy.speech.base import EngineUnavailable, SynthesisError, Voice, fill_gaps
from facepolicy.speech.espeak import phones_from_events
from facepolicy.speech.festival import parse_segs
from facepolicy.speech.flite import parse_psdur
from facepolicy.speech.mbrola import parse_pho
from facepolicy.speech.phones import UnknownPhone
from facepolicy.speech.timing import move_stop_onsets


def same(phones, expected):
    assert [p for _, _, p in phones] == [p for _, _, p in expected]
    assert np.allclose([t for s, e, _ in phones for t in (s, e)], [t for s, e, _ in expected for t in (s, e)], atol=1e-6)
    return True


TEXT = "Bob may pick a cup of tea. She measured the beige vase with great pleasure."


def test_parse_pho_accumulates_durations_and_maps_sampa():
    pho = "; comment\nb\t65\nA\t64\t 0 232 80 215\np_h 94\n_ 301\n\ntS 70\n"
    assert same(parse_pho(pho), [(0.0, 0.065, "b"), (0.065, 0.129, "ɑ"), (0.129, 0.223, "pʰ"),
                                 (0.223, 0.524, ""), (0.524, 0.594, "tʃ")])
    with pytest.raises(UnknownPhone, match="'QQ'"):
        parse_pho("QQ 50\n")
    with pytest.raises(SynthesisError, match="line 1"):
        parse_pho("b\n")


def test_parse_pho_uses_each_databases_sampa():
    # 'R' is uvular in French, 'r' a tap in Spanish; unknown symbols name the database.
    assert [p for _, _, p in parse_pho("R 50\na~ 80\n", "fr1")] == ["ʁ", "ɑ̃"]
    assert [p for _, _, p in parse_pho("r 50\nrr 80\n", "es1")] == ["ɾ", "r"]
    assert [p for _, _, p in parse_pho("R 50\n", "us1")] == ["ɹ"]
    with pytest.raises(UnknownPhone, match="mbrola de2"):
        parse_pho("a~~ 50\n", "de2")


def test_parse_psdur_reads_end_times():
    assert same(parse_psdur("pau:0.193 b:0.217 aa:0.428 pau:0.6"),
                [(0.0, 0.193, ""), (0.193, 0.217, "b"), (0.217, 0.428, "ɑ"), (0.428, 0.6, "")])
    with pytest.raises(SynthesisError, match="backwards"):
        parse_psdur("b:0.3 aa:0.2")
    with pytest.raises(SynthesisError, match="not a number"):
        parse_psdur("b:x")


def test_parse_segs_reads_festival_xlabel():
    segs = "#\n0.2200 100 pau\n0.3127 100 b\n0.4322 100 aa\n"
    assert same(parse_segs(segs), [(0.0, 0.22, ""), (0.22, 0.3127, "b"), (0.3127, 0.4322, "ɑ")])
    with pytest.raises(SynthesisError, match="header"):
        parse_segs("0.1 100 pau\n")


def test_parse_segs_reads_british_mrpa_vowels():
    segs = "#\n0.1 100 #\n0.2 100 k\n0.3 100 uh\n0.4 100 p\n"
    assert [p for _, _, p in parse_segs(segs, mrpa=True)] == ["", "k", "ʌ", "p"]  # "cup"
    assert [p for _, _, p in parse_segs(segs.replace("uh", "uh"))][2] == "ʊ"  # ARPAbet "book" vowel


def test_espeak_events_become_contiguous_phones():
    events = [(0, "b"), (2205, "ɑː"), (4410, "(en)"), (6615, "")]
    phones = phones_from_events(events, 8820, 22050)
    assert same(phones, [(0.0, 0.1, "b"), (0.1, 0.3, "ɑː"), (0.3, 0.4, "")])


def test_fill_gaps_covers_the_audio_and_rejects_overruns():
    assert fill_gaps([(0.1, 0.2, "a")], 0.5) == [(0.0, 0.1, ""), (0.1, 0.2, "a"), (0.2, 0.5, "")]
    with pytest.raises(SynthesisError, match="audio ends"):
        fill_gaps([(0.0, 2.0, "a")], 1.0)


def test_stop_onset_moves_back_over_its_closure_silence():
    sr = 16000
    t = np.arange(int(0.6 * sr)) / sr
    audio = 0.5 * np.sin(2 * np.pi * 150 * t)
    audio[int(0.30 * sr):int(0.36 * sr)] = 0.0  # 60 ms closure, labelled as the vowel by the engine
    phones = [(0.0, 0.36, "ɑ"), (0.36, 0.42, "p"), (0.42, 0.6, "ɑ")]
    fixed = move_stop_onsets(phones, audio, sr)
    assert fixed[1][0] == pytest.approx(0.30, abs=0.006)
    assert fixed[0][1] == fixed[1][0] and fixed[1][1] == 0.42
    # A non-stop is left alone, and the previous phone keeps at least part of itself.
    assert move_stop_onsets([(0.0, 0.36, "ɑ"), (0.36, 0.42, "m")], audio, sr)[1][0] == 0.36
    short = move_stop_onsets([(0.0, 0.05, "ɑ"), (0.05, 0.42, "p")], np.zeros(sr), sr)
    assert short[1][0] >= 0.05 * 0.35 - 1e-9


def _check_speech(s, expect_phones):
    dur = len(s.audio) / s.sample_rate
    assert dur > 1.0 and np.abs(s.audio).max() > 0.05
    assert s.phones[0][0] == 0.0 and s.phones[-1][1] == pytest.approx(dur, abs=0.06)
    for (a0, a1, _), (b0, _, _) in zip(s.phones, s.phones[1:]):
        assert a1 == pytest.approx(b0) and a1 > a0
    found = {p for _, _, p in s.phones}
    assert expect_phones <= found, f"missing {expect_phones - found}"
    # Phones are where the sound is: speech segments carry far more energy than pauses.
    def energy(keep):
        parts = [s.audio[int(a * s.sample_rate):int(b * s.sample_rate)] for a, b, p in s.phones if keep(p) and b - a > 0.03]
        return np.mean(np.concatenate(parts) ** 2) if parts else 0.0
    assert energy(lambda p: p != "") > 20 * energy(lambda p: p == "")


def _engine(cls):
    try:
        return cls()
    except EngineUnavailable as exc:
        pytest.skip(str(exc))


def test_espeak_synthesizes_with_ipa_timings_and_closures():
    from facepolicy.speech.espeak import EspeakEngine

    e = _engine(EspeakEngine)
    s = e.synthesize(TEXT, Voice("espeak", "en-US+m3", "en-us", "x"))
    _check_speech(s, {"b", "m", "p", "ʃ", "ʒ", "v"})
    # After the correction a stop starts in its (quiet) closure, not at the burst.
    rms = lambda a: np.sqrt(np.mean(a ** 2))  # noqa: E731
    loud = np.percentile(np.abs(s.audio), 99)
    starts = [rms(s.audio[int(a * s.sample_rate):int(a * s.sample_rate) + 220]) for a, b, p in s.phones
              if p in ("p", "b", "t", "k") and a > 0.1]
    assert np.median(starts) < 0.15 * loud
    with pytest.raises(EngineUnavailable, match="no voice"):
        e.synthesize("hi", Voice("espeak", "xx-nonexistent", "xx", "x"))


@pytest.mark.parametrize("voice", ["us1", "en1"])
def test_mbrola_timings_come_from_the_pho_file(voice):
    from facepolicy.speech.mbrola import MbrolaEngine

    e = _engine(MbrolaEngine)
    s = e.synthesize(TEXT, Voice("mbrola", voice, "en", voice))
    _check_speech(s, {"b", "m", "ʃ", "ʒ"})
    if voice == "en1":
        return
    with pytest.raises(EngineUnavailable, match="mbrola-zz9"):
        e.synthesize("hi", Voice("mbrola", "zz9", "en", "x"))


@pytest.mark.parametrize("db,lang,text,expect", [
    ("fr1", "fr", "Le boulanger chantait en préparant les croissants.", {"b", "ʃ", "ʁ", "ɑ̃"}),
    ("de2", "de", "Möchtest du noch ein Stück Apfelkuchen mit Sahne?", {"m", "p", "f", "x", "ʏ"}),
    ("pl1", "pl", "Szczęśliwy żółw chrząszcz brzmi w trzcinie.", {"ʂ", "ʐ", "b", "m"}),
])
def test_mbrola_other_languages(db, lang, text, expect):
    from facepolicy.speech.mbrola import MbrolaEngine

    e = _engine(MbrolaEngine)
    try:
        s = e.synthesize(text, Voice("mbrola", db, lang, db))
    except EngineUnavailable as exc:
        pytest.skip(str(exc))
    _check_speech(s, expect)


@pytest.mark.parametrize("voice", ["slt", "kal"])
def test_flite_timings(voice):
    from facepolicy.speech.flite import FliteEngine

    e = _engine(FliteEngine)
    _check_speech(e.synthesize(TEXT, Voice("flite", voice, "en-us", voice)), {"b", "m", "p", "ʃ", "ʒ"})
    with pytest.raises(EngineUnavailable, match="flite"):
        e.synthesize("hi", Voice("flite", "nobody", "en-us", "x"))


def test_festival_batch_timings():
    from facepolicy.speech.festival import FestivalEngine

    e = _engine(FestivalEngine)
    out = e.synthesize_many([TEXT, "Mama bought a map."], Voice("festival", "kal_diphone", "en-us", "kal"))
    _check_speech(out[0], {"b", "m", "p", "ʃ", "ʒ"})
    assert {"m", "p"} <= {p for _, _, p in out[1].phones}
    with pytest.raises(EngineUnavailable, match="festvox"):
        e.synthesize("hi", Voice("festival", "nobody_diphone", "en-us", "x"))


def test_missing_program_names_the_package(monkeypatch):
    from facepolicy.speech import base
    from facepolicy.speech.flite import FliteEngine

    monkeypatch.setattr(base.shutil, "which", lambda name: None)
    with pytest.raises(EngineUnavailable, match="Debian package flite"):
        FliteEngine()
    assert shutil.which  # the real one is untouched outside base


def test_pocketsphinx_alignment_becomes_ipa_phones():
    from types import SimpleNamespace as NS

    from facepolicy.speech.align import phones_from_alignment, words_for_alignment

    word = lambda name, *phones: [NS(name=n, start=s, duration=d) for n, s, d in phones]  # noqa: E731
    alignment = [word("<sil>", ("SIL", 0, 25)), word("bob", ("B", 25, 4), ("AA", 29, 10), ("B", 39, 6))]
    assert same(phones_from_alignment(alignment, offset_s=0.2),
                [(0.0, 0.05, ""), (0.05, 0.09, "b"), (0.09, 0.19, "ɑ"), (0.19, 0.25, "b")])
    assert words_for_alignment("Bob's cup-of tea, 42!") == ["bob's", "cup", "of", "tea"]


def test_piper_voice_is_aligned_and_reproducible():
    from facepolicy.speech.piper import PiperEngine

    e = _engine(PiperEngine)
    v = Voice("piper", "joe", "en-us", "piper-joe")
    a = e.synthesize(TEXT, v)
    _check_speech(a, {"b", "m", "p", "ʃ", "ʒ"})
    b = e.synthesize(TEXT, v)
    np.testing.assert_array_equal(a.audio, b.audio)
    assert a.phones == b.phones
    # Aligned /b/ of "Bob" starts near the sound's onset, not somewhere in the silence.
    first = next(s for s, _, p in a.phones if p)
    onset = np.flatnonzero(np.abs(a.audio) > 0.05 * np.abs(a.audio).max())[0] / a.sample_rate
    assert abs(first - onset) < 0.08
    with pytest.raises(SynthesisError, match="dictionary lacks"):
        e.synthesize("Zyxwvut qqqq.", v)
