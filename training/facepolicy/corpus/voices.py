"""Which voices each corpus size speaks with, and how many utterances each says."""
from __future__ import annotations

from ..speech.base import Voice

ENGLISH_ACCENTS = [("en-US", "en-us"), ("en", "en-gb"), ("en-GB-scotland", "en-gb-scotland"),
                   ("en-GB-x-rp", "en-gb-x-rp"), ("en-029", "en-029"), ("en-US-nyc", "en-us-nyc"),
                   ("en-GB-x-gbclan", "en-gb-x-gbclan"), ("en-GB-x-gbcwmd", "en-gb-x-gbcwmd")]
# espeak-ng voice variants (formant sets) with a speaking rate and pitch that suit each.
VARIANTS = [("m1", 160, 45), ("f2", 170, 62), ("m3", 150, 40), ("f4", 175, 58), ("m7", 165, 50),
            ("f1", 160, 66), ("m5", 180, 38), ("f5", 155, 55), ("klatt", 165, 48), ("m2", 170, 44)]
OTHER_LANGUAGES = [("de", "de"), ("fr", "fr"), ("es", "es"), ("it", "it"), ("pt-BR", "pt-BR"), ("nl", "nl"),
                   ("pl", "pl"), ("ru", "ru")]

# The human behind voices that several engines share, so that they land in one split.
PERSONS = {("flite", "slt"): "cmu-slt", ("festival", "cmu_us_slt_arctic_hts"): "cmu-slt",
           ("flite", "kal"): "cmu-kal", ("flite", "kal16"): "cmu-kal", ("festival", "kal_diphone"): "cmu-kal",
           ("flite", "rms"): "cmu-rms", ("flite", "awb"): "cmu-awb"}

# Engines in the order the held-out test engine rotates through as the seed changes.
HOLDOUT_ROTATION = ["mbrola", "flite", "festival"]


def _espeak(name: str, language: str, variant: str, rate: int, pitch: int) -> Voice:
    voice_name = f"{name}+{variant}"
    return Voice("espeak", voice_name, language, f"espeak-{voice_name}", (("rate", rate), ("pitch", pitch)))


def _other(engine: str, name: str, language: str, **params: float) -> Voice:
    return Voice(engine, name, language, PERSONS.get((engine, name), f"{engine}-{name}"), tuple(params.items()))


def voice_plan(size: str) -> list[tuple[Voice, int]]:
    """[(voice, number of utterances)] for 'tiny' or 'default'."""
    if size == "tiny":
        return [
            (_espeak("en-US", "en-us", "m3", 160, 45), 3), (_espeak("en-GB-x-rp", "en-gb-x-rp", "f2", 170, 60), 2),
            (_espeak("de", "de", "m1", 160, 48), 2), (_espeak("en-029", "en-029", "f4", 165, 55), 2),
            (_other("mbrola", "us1", "en-us"), 2), (_other("flite", "slt", "en-us"), 2),
            (_other("flite", "rms", "en-us"), 2), (_other("flite", "awb", "en-gb-scotland"), 2),
            (_other("festival", "kal_diphone", "en-us"), 2), (_other("piper", "joe", "en-us"), 2),
        ]
    if size != "default":
        raise ValueError(f"unknown corpus size {size!r}; expected tiny or default")
    plan: list[tuple[Voice, int]] = []
    for k, (name, lang) in enumerate(ENGLISH_ACCENTS):
        for j in range(3):  # three variants per accent, different for neighbouring accents
            variant, rate, pitch = VARIANTS[(3 * k + j) % len(VARIANTS)]
            plan.append((_espeak(name, lang, variant, rate, pitch), 40))
    for k, (name, lang) in enumerate(OTHER_LANGUAGES):
        for j in range(2):
            variant, rate, pitch = VARIANTS[(2 * k + j + 5) % len(VARIANTS)]
            plan.append((_espeak(name, lang, variant, rate, pitch), 25))
    for db in ("us1", "us2", "us3", "en1"):
        lang = "en-gb" if db == "en1" else "en-us"
        plan.append((_other("mbrola", db, lang), 90))
    # The other languages through a second engine too, so that they are not all espeak's sound.
    for db, lang in (("fr1", "fr"), ("de2", "de"), ("es1", "es"), ("it3", "it"), ("nl2", "nl"), ("pl1", "pl"), ("br1", "pt-BR")):
        plan.append((_other("mbrola", db, lang), 35))
    for name, lang in (("slt", "en-us"), ("rms", "en-us"), ("awb", "en-gb-scotland"), ("kal16", "en-us")):
        plan.append((_other("flite", name, lang), 130))
    plan.append((_other("flite", "kal", "en-us", stretch=1.1), 40))  # 8 kHz: a telephone-band voice
    plan.append((_other("festival", "kal_diphone", "en-us"), 130))
    plan.append((_other("festival", "cmu_us_slt_arctic_hts", "en-us"), 130))
    plan.append((_other("festival", "rab_diphone", "en-gb"), 90))
    plan.append((_other("festival", "ked_diphone", "en-us"), 90))
    plan.append((_other("piper", "joe", "en-us"), 220))  # the one neural voice: closest to real speech
    return plan
