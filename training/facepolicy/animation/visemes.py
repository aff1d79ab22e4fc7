"""IPA phones -> mouth visemes (the classes VISEME_CLASSES, which the datasets' per-frame labels
index), with the ARKit pose and coarticulation dominance of each viseme."""
from __future__ import annotations

import unicodedata
from dataclasses import dataclass

# Per-frame mouth classes for auxiliary losses. The 15 visemes of the widely used Oculus/MPEG-4
# style set; index = id. 'sil' is also used for frames with no phone information.
VISEME_CLASSES: list[str] = [
    "sil",  # 0  silence / mouth at rest
    "PP",   # 1  p b m: lips fully closed
    "FF",   # 2  f v: lower lip to upper teeth
    "TH",   # 3  th dh: tongue between teeth
    "DD",   # 4  t d: tongue tip at the ridge, jaw slightly open
    "kk",   # 5  k g ng: back of the tongue, jaw open
    "CH",   # 6  ch j sh zh: lips protruded, teeth close
    "SS",   # 7  s z: teeth close, lips spread
    "nn",   # 8  n l: tongue tip, jaw slightly open
    "RR",   # 9  r: lips slightly rounded
    "aa",   # 10 open vowels (a, ɑ, æ, ʌ)
    "E",    # 11 mid front vowels (e, ɛ, ə)
    "I",    # 12 close front vowels (i, ɪ, j)
    "O",    # 13 rounded mid/open back vowels (o, ɔ)
    "U",    # 14 close rounded vowels (u, ʊ, w)
]
VISEME_ID: dict[str, int] = {name: i for i, name in enumerate(VISEME_CLASSES)}

# Marks that do not change the mouth shape: stress, length, aspiration, syllabicity, tones...
_IGNORED = set("ˈˌːˑʰʲʷˠˤ̩̯̃ʼ̥̬̤̰̪̺̻̹̜̟̠̈̽˞ʱ‿̆͡") | {"-", ".", "'"}

_CONSONANTS = [
    # Multi-letter affricates first so that 'tʃ' is not read as 't'.
    (("tʃ", "dʒ", "tɕ", "dʑ", "ʈʂ", "ɖʐ", "ʃ", "ʒ", "ɕ", "ʑ", "ʂ", "ʐ"), "CH"),
    (("ts", "dz"), "SS"),
    (("p", "b", "m", "ɸ", "β"), "PP"),
    (("f", "v", "ɱ", "ʋ"), "FF"),
    (("θ", "ð"), "TH"),
    (("t", "d", "ʈ", "ɖ", "ɾ", "ɽ"), "DD"),
    (("s", "z"), "SS"),
    (("n", "l", "ɲ", "ɳ", "ɫ", "ʎ", "ɭ", "ɬ", "ɮ", "ɺ"), "nn"),
    (("r", "ɹ", "ɻ", "ʀ", "ɚ", "ɝ"), "RR"),
    (("k", "g", "ɡ", "ŋ", "q", "ɢ", "x", "ɣ", "χ", "ʁ", "c", "ɟ", "ç", "ʝ", "ɰ", "h", "ɦ", "ħ", "ʕ", "ʔ"), "kk"),
]
_VOWELS = {
    "a": "aa", "ɑ": "aa", "æ": "aa", "ʌ": "aa", "ɐ": "aa", "ɶ": "aa", "ä": "aa",
    "e": "E", "ɛ": "E", "ə": "E", "ɜ": "E", "ɘ": "E", "ɞ": "E", "ᵻ": "I",
    "i": "I", "ɪ": "I", "j": "I", "ɨ": "I", "ɯ": "I", "ɤ": "E",
    "o": "O", "ɔ": "O", "ɒ": "O", "œ": "O", "ø": "O", "ɵ": "O",
    "u": "U", "ʊ": "U", "w": "U", "y": "U", "ʏ": "U", "ʉ": "U", "ɥ": "U", "ʍ": "U",
}


def _clean(phone: str) -> str:
    phone = unicodedata.normalize("NFD", phone)
    return "".join(ch for ch in phone if ch not in _IGNORED and not unicodedata.combining(ch))


def viseme_segments(phone: str) -> list[tuple[float, str]]:
    """[(start fraction within the phone, viseme)], e.g. 'aɪ' -> [(0, 'aa'), (0.5, 'I')]:
    diphthongs glide from their first to their second vowel."""
    p = _clean(phone)
    if not p:
        # espeak emits palatalisation ('ʲ') as a phone of its own in Slavic languages: a brief /j/.
        return [(0.0, "I" if "ʲ" in phone else "sil")]
    for prefixes, vis in _CONSONANTS:
        if p.startswith(prefixes):
            return [(0.0, vis)]
    vowels = [_VOWELS[ch] for ch in p if ch in _VOWELS]
    if not vowels:
        raise ValueError(f"phone {phone!r}: no viseme rule for its letters; add them to facepolicy/animation/visemes.py")
    if len(vowels) == 1 or vowels[0] == vowels[-1]:
        return [(0.0, vowels[0])]
    if len(vowels) == 2:
        return [(0.0, vowels[0]), (0.5, vowels[1])]
    return [(0.0, vowels[0]), (0.35, vowels[1]), (0.7, vowels[2])]


def phone_viseme(phone: str) -> str:
    """The viseme a phone is labelled with (its first part)."""
    return viseme_segments(phone)[0][1]


@dataclass(frozen=True)
class VisemeShape:
    pose: dict[str, float]  # ARKit weights at full articulation (jaw before loudness scaling)
    dominance: float  # how strongly it resists its neighbours (Cohen & Massaro)
    anticipation: float  # 1/s: how fast its influence decays *before* it (small = starts early)
    carryover: float  # 1/s: how fast its influence decays after it


def _lr(name: str, v: float) -> dict[str, float]:
    return {f"{name}_L": v, f"{name}_R": v}


VISEMES: dict[str, VisemeShape] = {
    "sil": VisemeShape({"jawOpen": 0.02}, 0.35, 25.0, 25.0),
    # Bilabials: lips sealed (mouthClose cancels the jaw's lip opening) and pressed.
    "PP": VisemeShape({"jawOpen": 0.07, "mouthClose": 0.07, **_lr("mouthPress", 0.35), "mouthRollLower": 0.1}, 1.0, 35.0, 40.0),
    "FF": VisemeShape({"jawOpen": 0.1, "mouthRollLower": 0.55, **_lr("mouthUpperUp", 0.2), "mouthShrugUpper": 0.1}, 0.9, 30.0, 35.0),
    "TH": VisemeShape({"jawOpen": 0.16, "tongueOut": 0.3, **_lr("mouthUpperUp", 0.1)}, 0.5, 25.0, 25.0),
    "DD": VisemeShape({"jawOpen": 0.16, **_lr("mouthStretch", 0.1), **_lr("mouthUpperUp", 0.08)}, 0.3, 20.0, 20.0),
    "kk": VisemeShape({"jawOpen": 0.22, **_lr("mouthStretch", 0.08)}, 0.2, 18.0, 18.0),
    "CH": VisemeShape({"jawOpen": 0.1, "mouthFunnel": 0.45, "mouthPucker": 0.25, **_lr("mouthUpperUp", 0.2),
                       **_lr("mouthLowerDown", 0.15)}, 0.8, 18.0, 25.0),
    "SS": VisemeShape({"jawOpen": 0.07, **_lr("mouthStretch", 0.3), **_lr("mouthSmile", 0.12),
                       **_lr("mouthUpperUp", 0.12), **_lr("mouthLowerDown", 0.12)}, 0.7, 25.0, 25.0),
    "nn": VisemeShape({"jawOpen": 0.14, **_lr("mouthStretch", 0.1)}, 0.3, 20.0, 20.0),
    "RR": VisemeShape({"jawOpen": 0.13, "mouthFunnel": 0.25, "mouthPucker": 0.3}, 0.5, 15.0, 20.0),
    "aa": VisemeShape({"jawOpen": 0.28, **_lr("mouthLowerDown", 0.3), **_lr("mouthUpperUp", 0.12), **_lr("mouthStretch", 0.08)}, 0.6, 20.0, 20.0),
    "E": VisemeShape({"jawOpen": 0.24, **_lr("mouthStretch", 0.25), **_lr("mouthSmile", 0.12), **_lr("mouthLowerDown", 0.18)}, 0.55, 20.0, 20.0),
    "I": VisemeShape({"jawOpen": 0.13, **_lr("mouthStretch", 0.35), **_lr("mouthSmile", 0.28), **_lr("mouthUpperUp", 0.08)}, 0.55, 20.0, 20.0),
    # Rounding is anticipated far ahead (low anticipation rate): lips round during preceding consonants.
    "O": VisemeShape({"jawOpen": 0.26, "mouthFunnel": 0.55, "mouthPucker": 0.25}, 0.7, 8.0, 15.0),
    "U": VisemeShape({"jawOpen": 0.11, "mouthPucker": 0.75, "mouthFunnel": 0.35}, 0.75, 8.0, 15.0),
}
