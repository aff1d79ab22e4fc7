"""Every engine's phone symbols mapped to IPA, the one phone alphabet the corpus stores.
Silence is the empty string."""
from __future__ import annotations

SILENCE = ""

# CMU/ARPAbet as flite and festival's US voices print it (lowercase, no stress digits).
ARPABET_TO_IPA = {
    "pau": "", "h#": "", "sil": "", "#": "", "brth": "",
    "aa": "ɑ", "ae": "æ", "ah": "ʌ", "ao": "ɔ", "aw": "aʊ", "ax": "ə", "axr": "ɚ", "ay": "aɪ",
    "eh": "ɛ", "er": "ɝ", "ey": "eɪ", "ih": "ɪ", "ix": "ɨ", "iy": "i", "ow": "oʊ", "oy": "ɔɪ",
    "uh": "ʊ", "uw": "u", "ux": "ʉ",
    "b": "b", "ch": "tʃ", "d": "d", "dh": "ð", "dx": "ɾ", "el": "l̩", "em": "m̩", "en": "n̩",
    "f": "f", "g": "ɡ", "hh": "h", "h": "h", "jh": "dʒ", "k": "k", "l": "l", "m": "m", "n": "n",
    "ng": "ŋ", "nx": "ɾ̃", "p": "p", "q": "ʔ", "r": "ɹ", "s": "s", "sh": "ʃ", "t": "t", "th": "θ",
    "v": "v", "w": "w", "wh": "ʍ", "y": "j", "z": "z", "zh": "ʒ",
}

# British festival voices (kal is US, but the mrpa set appears in some festival lexicons).
MRPA_EXTRA = {"@": "ə", "@@": "ɜ", "uu": "u", "ii": "i", "oo": "ɔ", "o": "ɒ", "a": "æ", "e": "ɛ",
              "i": "ɪ", "u": "ʊ", "uh": "ʌ", "ai": "aɪ", "ei": "eɪ", "oi": "ɔɪ", "ou": "əʊ",
              "au": "aʊ", "i@": "ɪə", "e@": "ɛə", "u@": "ʊə", "j": "j", "y": "j"}

# SAMPA as the MBROLA en1/us1/us2/us3 databases name their phones (via espeak-ng's mb voices).
SAMPA_TO_IPA = {
    "_": "", "#": "",
    "p": "p", "b": "b", "t": "t", "d": "d", "k": "k", "g": "ɡ", "p_h": "pʰ", "t_h": "tʰ", "k_h": "kʰ",
    "tS": "tʃ", "dZ": "dʒ", "f": "f", "v": "v", "T": "θ", "D": "ð", "s": "s", "z": "z", "S": "ʃ",
    "Z": "ʒ", "h": "h", "m": "m", "n": "n", "N": "ŋ", "l": "l", "5": "ɫ", "r": "ɹ", "R": "ɹ",
    "w": "w", "j": "j", "?": "ʔ", "4": "ɾ", "m=": "m̩", "n=": "n̩", "l=": "l̩", "r=": "ɚ",
    "i": "i", "i:": "iː", "I": "ɪ", "e": "ɛ", "E": "ɛ", "{": "æ", "A": "ɑ", "A:": "ɑː", "Q": "ɒ",
    "O": "ɔ", "O:": "ɔː", "O2": "ɔ", "o": "o", "U": "ʊ", "u": "u", "u:": "uː", "V": "ʌ", "@": "ə",
    "3": "ɜ", "3:": "ɜː", "3`": "ɝ", "@`": "ɚ", "6": "ɐ",
    "EI": "eɪ", "eI": "eɪ", "AI": "aɪ", "aI": "aɪ", "OI": "ɔɪ", "aU": "aʊ", "@U": "əʊ", "oU": "oʊ",
    "I@": "ɪə", "e@": "ɛə", "E@": "ɛə", "U@": "ʊə",
}


class UnknownPhone(ValueError):
    pass


def to_ipa(symbol: str, table: dict[str, str], engine: str) -> str:
    try:
        return table[symbol]
    except KeyError:
        raise UnknownPhone(f"{engine}: phone symbol {symbol!r} has no IPA mapping in facepolicy/speech/phones.py; "
                           "add it to the engine's table") from None

# The other-language MBROLA databases use their language's SAMPA, which reuses some letters for
# other sounds (R is uvular in French and German, r a tap in Spanish): per-database overrides.
MBROLA_DATABASES = {
    "fr1": {"2": "ø", "9": "œ", "9~": "œ̃", "a": "a", "a~": "ɑ̃", "e~": "ɛ̃", "o~": "ɔ̃", "y": "y", "R": "ʁ",
            "H": "ɥ", "e": "e", "o": "o", "J": "ɲ"},
    "de2": {"2:": "øː", "2": "ø", "9": "œ", "C": "ç", "E:": "ɛː", "OY": "ɔʏ", "Y": "ʏ", "a": "a", "a:": "aː",
            "e:": "eː", "o:": "oː", "pf": "pf", "ts": "ts", "x": "x", "y:": "yː", "y": "y", "R": "ʁ", "e": "e",
            "o": "o", "aU": "aʊ", "aI": "aɪ", "6": "ɐ"},
    "es1": {"J": "ɲ", "L": "ʎ", "a": "a", "e/": "e", "o/": "o", "x": "x", "r": "ɾ", "rr": "r", "e": "e", "o": "o",
            "B": "β", "G": "ɣ", "jj": "ʝ"},
    "it3": {"E1": "ɛ", "J": "ɲ", "L": "ʎ", "O1": "ɔ", "a": "a", "a1": "a", "dz": "dz", "e1": "e", "i/": "i",
            "i1": "i", "o1": "o", "ss": "s", "ts": "ts", "ts2": "ts", "u1": "u", "e": "e", "o": "o", "r": "r",
            "dz2": "dz", "tS2": "tʃ", "dZ2": "dʒ"},
    "nl2": {"2": "ø", "9y": "œy", "Au": "ʌu", "Ei": "ɛi", "G": "ɣ", "L": "ɫ", "Y": "ʏ", "a": "a", "x": "x",
            "y": "y", "r": "r", "e": "e", "o": "o", "a:": "aː", "e:": "eː", "o:": "oː", "2:": "øː"},
    "pl1": {"E#": "ɛ̃", "a": "a", "dz": "dz", "dz'": "dʑ", "n'": "ɲ", "o~": "ɔ̃", "s'": "ɕ", "ts": "ts", "ts'": "tɕ",
            "x": "x", "z'": "ʑ", "r": "r", "S": "ʂ", "Z": "ʐ", "tS": "tʂ", "dZ": "dʐ", "I": "ɨ", "e": "ɛ", "o": "ɔ"},
    "br1": {"a": "a", "am": "ɐ̃", "ee": "ɛ", "em": "ẽ", "im": "ĩ", "nh": "ɲ", "om": "õ", "oo": "ɔ", "r2": "ɾ",
            "rr": "x", "s2": "s", "um": "ũ", "x": "ʃ", "y": "j", "e": "e", "o": "o", "lh": "ʎ"},
}
