"""Transcript phones from espeak-ng for the real-speech corpus and the any-language aligner."""
from __future__ import annotations

import shutil

import pytest
from facepolicy.animation import phone_viseme
from facepolicy.realspeech.phones import map_to_inventory, normalize_phone, parse_espeak_ipa, transcript_phones

needs_espeak = pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng not installed")


def test_parse_espeak_ipa_words_clauses_switches_and_marks():
    # espeak-ng --ipa --sep=_ output: words by spaces, clauses by new lines, language switches in brackets,
    # empty phonemes (double separators), stress marks, Danish stød and its non-IPA symbols.
    out = "h_ə_l_ˈoʊ\n(en)_w_ˈɜː_l_d_(fr)\np__rʲ_i_vʲ_ˈe_t m_ε_ð d_ˈ?ɑ_j ʋ_ʔʌ_d\n"
    assert parse_espeak_ipa(out) == ["", "h", "ə", "l", "oʊ", "", "w", "ɜː", "l", "d", "", "p", "rʲ", "i", "vʲ", "e",
                                     "t", "", "m", "ɛ", "ð", "", "d", "ɑ", "j", "", "ʋ", "ʌ", "d", ""]
    assert parse_espeak_ipa("") == [""]
    assert normalize_phone("ˌa") == "a" and normalize_phone("ʔ") == "ʔ"


def test_map_to_inventory_nearest_spelling_then_viseme():
    inv = {"", "p", "r", "i", "e", "a", "u", "o", "m"}
    assert map_to_inventory("rʲ", inv) == ["r"]
    assert map_to_inventory("iː", inv) == ["i"]
    assert map_to_inventory("aʊ", {"a", "ʊ"}) == ["a", "ʊ"]
    assert map_to_inventory("b", inv) == ["m"]  # same viseme (PP): the shortest member
    assert map_to_inventory("", inv) == [""]
    with pytest.raises(ValueError, match="no counterpart"):
        map_to_inventory("k", {"p"})


@needs_espeak
@pytest.mark.parametrize("text,lang", [("Peter bought a map.", "en-us"), ("Dobrý den, jak se máš?", "cs"),
                                       ("Привет, как дела? Молоко.", "ru"), ("Καλημέρα σας", "el"),
                                       ("Bună ziua, mulțumesc!", "ro"), ("Hvordan går det med dig?", "da"),
                                       ("Grazie per aver chiamato.", "it"), ("Hola, gracias por llamar.", "es-419")])
def test_transcript_phones_every_phone_has_a_viseme(text, lang):
    phones = transcript_phones(text, lang)
    assert phones[0] == "" and phones[-1] == ""
    assert all(not (a == "" and b == "") for a, b in zip(phones, phones[1:]))
    assert sum(1 for p in phones if p) >= 6
    for p in phones:
        phone_viseme(p)  # raises for a symbol the animation rules do not know


@needs_espeak
def test_transcript_phones_english_and_inventory():
    assert transcript_phones("Peter bought a map", "en-us") == ["", "p", "iː", "ɾ", "ɚ", "", "b", "ɔː", "t", "", "ɐ", "",
                                                                "m", "æ", "p", ""]
    inv = {"", "p", "i", "t", "b", "ɔ", "m", "æ", "ə", "ɹ", "d", "a"}
    phones = transcript_phones("Peter bought a map", "en-us", inventory=inv)
    assert set(phones) <= inv and phones[1] == "p"
