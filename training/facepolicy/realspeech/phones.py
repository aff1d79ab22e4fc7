"""A transcript's phones in any language, from espeak-ng, in the corpus's IPA phone alphabet.

The synthetic corpus stores the phones espeak-ng's phoneme events name (IPA, stress marks removed,
NFC). `transcript_phones` asks espeak-ng for the same phoneme list of a text (`espeak-ng -q --ipa
--sep=_ -v VOICE`, one phoneme per `_`, words separated by spaces, clauses by new lines) and
normalises it the same way, so that an aligner trained on the synthetic corpus knows the symbols.
Word and clause boundaries become "" (an optional silence: the aligner may give it zero length).

    >>> transcript_phones("Peter bought a map", "en-us")
    ['', 'p', 'iː', 'ɾ', 'ɚ', '', 'b', 'ɔː', 't', '', 'ɐ', '', 'm', 'æ', 'p', '']
"""
from __future__ import annotations

import shutil
import subprocess
import unicodedata
from functools import lru_cache

SILENCE = ""

# Marks espeak-ng prints that are not sounds of their own.
_STRESS = ("ˈ", "ˌ")
# Symbols espeak-ng prints outside the IPA for a few languages (Danish 'ε', '?' for stød).
_FIXES = {"ε": "ɛ", "?": ""}
_VOWEL_LETTERS = set("aɑæʌɐɶäeɛəɜɘɞᵻiɪɨɯɤoɔɒœøɵuʊyʏʉ")


class PhonemizerUnavailable(RuntimeError):
    """espeak-ng is not installed, or has no voice for a language; the message says what to install."""


def espeak_program() -> str:
    path = shutil.which("espeak-ng")
    if path is None:
        raise PhonemizerUnavailable("'espeak-ng' not found: install the Debian packages espeak-ng and espeak-ng-data "
                                    "(scripts/install-system.sh)")
    return path


def normalize_phone(phone: str) -> str:
    """One espeak-ng phoneme -> the corpus's spelling: no stress marks, NFC, a few of espeak-ng's
    non-IPA symbols fixed. A glottal stop fused to a vowel (Danish stød, 'ʔo') is a voice quality,
    not a mouth shape: the vowel alone."""
    p = unicodedata.normalize("NFC", phone.strip())
    for mark in _STRESS:
        p = p.replace(mark, "")
    for bad, good in _FIXES.items():
        p = p.replace(bad, good)
    if len(p) > 1 and p[0] == "ʔ" and p[1] in _VOWEL_LETTERS:
        p = p[1:]
    return p


def parse_espeak_ipa(output: str) -> list[str]:
    """espeak-ng's `--ipa --sep=_` output -> phones with "" at the start, the end and between words.
    '(en)'-style language switches are dropped, as are empty phonemes inside a word."""
    phones: list[str] = [SILENCE]
    for word in output.split():
        for token in word.split("_"):
            if token.startswith("(") and token.endswith(")"):
                continue
            p = normalize_phone(token)
            if p:
                phones.append(p)
        if phones[-1] != SILENCE:
            phones.append(SILENCE)
    return phones


@lru_cache(maxsize=4096)
def _espeak_ipa(text: str, voice: str) -> str:
    program = espeak_program()
    try:
        res = subprocess.run([program, "-q", "--ipa", "--sep=_", "-v", voice], input=text, capture_output=True,
                             text=True, timeout=60)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"espeak-ng did not phonemize {text[:60]!r} within 60 s") from None
    err = res.stderr.strip()
    if res.returncode != 0 or "not found" in err.lower() or "unknown" in err.lower():
        raise PhonemizerUnavailable(f"espeak-ng has no voice {voice!r} ({err or 'exit ' + str(res.returncode)}); "
                                    "install the Debian package espeak-ng-data, or pass one of `espeak-ng --voices`")
    return res.stdout


def transcript_phones(text: str, language: str, inventory: set[str] | frozenset[str] | None = None) -> list[str]:
    """IPA phones of `text` spoken in `language` (an espeak-ng voice code: 'en-us', 'cs', 'es-419', ...).

    Every "" is an optional silence: one at the start, the end, and each word boundary (never two
    in a row). With `inventory` (e.g. the phones an acoustic model knows), every phone is mapped to
    a member of it by `map_to_inventory`."""
    # New lines would end a clause mid-sentence in espeak-ng's reading; a text's lines are one passage.
    phones = parse_espeak_ipa(_espeak_ipa(" ".join(text.split()), language))
    if inventory is not None:
        phones = [q for p in phones for q in map_to_inventory(p, inventory)]
        phones = [p for k, p in enumerate(phones) if not (p == SILENCE and k and phones[k - 1] == SILENCE)]
    return phones


def _strip_marks(phone: str) -> str:
    """Without length, diacritics and secondary articulations ('tʲ' -> 't', 'ɔ̃' -> 'ɔ', 'iː' -> 'i')."""
    from ..animation.visemes import _clean

    return unicodedata.normalize("NFC", _clean(phone))


def map_to_inventory(phone: str, inventory: set[str] | frozenset[str]) -> list[str]:
    """One phone -> one or more phones of `inventory`, the nearest by spelling, then by mouth shape:
    itself; without length marks or diacritics; letter by letter (a diphthong into its vowels); a
    member with the same viseme. Silence stays silence."""
    if phone == SILENCE or phone in inventory:
        return [phone]
    stripped = _strip_marks(phone)
    for cand in (phone.replace("ː", ""), stripped, stripped + "ː"):
        if cand and cand in inventory:
            return [cand]
    if len(stripped) > 1:
        parts = [_strip_marks(ch) for ch in stripped]
        if all(p in inventory for p in parts):
            return parts
    from ..animation.visemes import phone_viseme

    try:
        vis = phone_viseme(phone)
    except ValueError:
        vis = None
    same = sorted((p for p in inventory if p and _viseme_or_none(p) == vis), key=lambda p: (len(p), p))
    if same:
        return [same[0]]
    raise ValueError(f"phone {phone!r} has no counterpart in the inventory of {len(inventory)} phones")


def _viseme_or_none(phone: str) -> str | None:
    from ..animation.visemes import phone_viseme

    try:
        return phone_viseme(phone)
    except ValueError:
        return None
