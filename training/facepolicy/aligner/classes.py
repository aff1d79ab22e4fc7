"""A language-universal phone-class inventory: any IPA phone string -> the broad articulatory
classes an acoustic model can learn from a few languages and apply to all of them.

A phone maps to a short sequence of *states*, one per articulatory target it passes through:
/p/ -> [bilabial voiceless stop], /aɪ/ -> [open front vowel, close front vowel],
/tʃ/ -> [coronal voiceless stop, postalveolar voiceless sibilant]. The map works letter by letter
on the IPA base letters (diacritics, stress, length, aspiration and palatalisation marks dropped),
so languages the corpus never spoke map too. A letter outside the table gives the WILDCARD state,
which the aligner scores as "any speech sound"."""
from __future__ import annotations

import unicodedata
from functools import lru_cache

SILENCE_CLASS = "sil"

# (class name, IPA base letters). Index in this list = class id.
CLASS_LETTERS: list[tuple[str, str]] = [
    ("sil", ""),
    ("stop_lab_vl", "p"),
    ("stop_lab_vd", "b"),
    ("stop_cor_vl", "tʈc"),
    ("stop_cor_vd", "dɖɟ"),
    ("stop_dor_vl", "kq"),
    ("stop_dor_vd", "ɡgɢ"),
    ("nasal_lab", "mɱ"),
    ("nasal_cor", "nɳɲ"),
    ("nasal_dor", "ŋɴ"),
    ("fric_lab_vl", "fɸ"),
    ("fric_lab_vd", "vβʋⱱ"),
    ("fric_dent_vl", "θ"),
    ("fric_dent_vd", "ð"),
    ("sib_alv_vl", "s"),
    ("sib_alv_vd", "z"),
    ("sib_post_vl", "ʃɕʂ"),
    ("sib_post_vd", "ʒʑʐ"),
    ("fric_dor_vl", "xχçħ"),
    ("fric_dor_vd", "ɣʁʕʀʝ"),
    ("fric_glottal", "hɦ"),
    ("lateral", "lɫʎɭʟɬɮɺ"),
    ("rhotic", "ɹɻ"),
    ("tap_trill", "rɾɽ"),
    ("glide_pal", "jɥ"),
    ("glide_lab", "wʍɰ"),
    ("v_close_front", "iɪᵻ"),
    ("v_close_front_round", "yʏ"),
    ("v_close_central", "ɨʉɯ"),
    ("v_close_back", "uʊ"),
    ("v_mid_front", "eɛ"),
    ("v_mid_front_round", "øœɶ"),
    ("v_mid_central", "əɘɵɜɞɐ"),
    ("v_mid_back", "oɔɤ"),
    ("v_open_front", "aæ"),
    ("v_open_back", "ɑɒʌ"),
]
CLASSES: list[str] = [name for name, _ in CLASS_LETTERS]
CLASS_ID: dict[str, int] = {name: i for i, name in enumerate(CLASSES)}
SILENCE_ID = CLASS_ID[SILENCE_CLASS]
N_CLASSES = len(CLASSES)
WILDCARD = -1  # a state that is "some speech sound we have no class for"

LETTER_CLASS: dict[str, int] = {ch: i for i, (_, letters) in enumerate(CLASS_LETTERS) for ch in letters}
# Letters that stand for two targets in one symbol.
LETTER_SEQUENCE: dict[str, tuple[int, ...]] = {
    "ɚ": (CLASS_ID["v_mid_central"], CLASS_ID["rhotic"]),
    "ɝ": (CLASS_ID["v_mid_central"], CLASS_ID["rhotic"]),
    "ʧ": (CLASS_ID["stop_cor_vl"], CLASS_ID["sib_post_vl"]),
    "ʤ": (CLASS_ID["stop_cor_vd"], CLASS_ID["sib_post_vd"]),
    "ʦ": (CLASS_ID["stop_cor_vl"], CLASS_ID["sib_alv_vl"]),
    "ʣ": (CLASS_ID["stop_cor_vd"], CLASS_ID["sib_alv_vd"]),
    "ʨ": (CLASS_ID["stop_cor_vl"], CLASS_ID["sib_post_vl"]),
    "ʥ": (CLASS_ID["stop_cor_vd"], CLASS_ID["sib_post_vd"]),
    # A glottal stop is a closure: acoustically silence (and creak at its edges).
    "ʔ": (SILENCE_ID,),
}
# Marks that never make a state of their own: stress, length, tie bars, syllable breaks, and the
# modifier letters of aspiration, palatalisation, labialisation, velarisation, pharyngealisation,
# ejectives and rhoticity. (Combining diacritics are dropped by their Unicode category.)
IGNORED = set("ˈˌːˑ.|‖‿͜͡ʰʲʷˠˤʼ˞ⁿˡ̃'-_ :\"") | {"\u02de"}
MAX_STATES = 3


def base_letters(phone: str) -> str:
    """The IPA base letters of a phone: NFD-decomposed (ä -> a + ̈), combining marks and IGNORED
    modifier letters removed."""
    out = []
    for composed in unicodedata.normalize("NFC", phone):
        # A letter of the table stays whole (ç is a fricative, not c + cedilla).
        for ch in (composed,) if composed in LETTER_CLASS else unicodedata.normalize("NFD", composed):
            if ch in IGNORED or unicodedata.category(ch) == "Mn":
                continue
            out.append(ch.lower() if ch.isascii() else ch)
    return "".join(out)


@lru_cache(maxsize=None)
def phone_states(phone: str) -> tuple[int, ...]:
    """Class ids of the states a phone passes through, in order; () for silence ('').

    Consecutive letters of one class merge (a long vowel written 'aa' is one state); more than
    MAX_STATES targets keep the first, a middle one and the last (a triphthong's glide)."""
    letters = base_letters(phone)
    if phone == "" or (not letters and phone.strip() == ""):
        return ()
    states: list[int] = []
    for ch in letters:
        seq = LETTER_SEQUENCE.get(ch)
        if seq is None:
            seq = (LETTER_CLASS.get(ch, WILDCARD),)
        for c in seq:
            if not states or states[-1] != c:
                states.append(c)
    if not states:  # only marks: a lone palatalisation is a glide, anything else some speech sound
        states = [CLASS_ID["glide_pal"] if "ʲ" in phone else WILDCARD]
    if len(states) > MAX_STATES:
        states = [states[0], states[len(states) // 2], states[-1]]
    return tuple(states)


def is_silence(phone: str) -> bool:
    return phone_states(phone) == ()


def known(phone: str) -> bool:
    """Whether every state of the phone has a class (no WILDCARD fallback)."""
    return WILDCARD not in phone_states(phone)
