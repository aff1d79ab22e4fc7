"""Forced phone alignment of English speech to a known text with pocketsphinx's acoustic model
and dictionary: timings for audio that comes without them (the Piper voice, real recordings)."""
from __future__ import annotations

import re
from fractions import Fraction

import numpy as np
from scipy.signal import resample_poly

from .base import EngineUnavailable, Phones, SynthesisError
from .phones import ARPABET_TO_IPA, to_ipa

ALIGN_RATE = 16000
PAD_S = 0.2  # silence around the audio: the aligner needs a little room at both ends


def words_for_alignment(text: str) -> list[str]:
    return [w for w in re.sub(r"[^a-z' ]+", " ", text.lower().replace("-", " ")).split() if w.strip("'")]


def phones_from_alignment(alignment, offset_s: float, frame_s: float = 0.01) -> Phones:
    """pocketsphinx word/phone alignment (10 ms frames, ARPAbet, SIL) -> IPA phones."""
    out: Phones = []
    for word in alignment:
        for ph in word:
            s = ph.start * frame_s - offset_s
            e = (ph.start + ph.duration) * frame_s - offset_s
            name = ph.name.lower()
            ipa = "" if name in ("sil", "+nsn+", "+spn+", "+breath+") else to_ipa(name, ARPABET_TO_IPA, "pocketsphinx")
            out.append((max(s, 0.0), max(e, 0.0), ipa))
    return out


class Aligner:
    def __init__(self):
        try:
            from pocketsphinx import Decoder
        except ImportError:
            raise EngineUnavailable("pocketsphinx (forced alignment) is missing: pip install pocketsphinx") from None
        # Batch cepstral mean normalisation: each utterance is aligned on its own statistics, so the
        # result does not depend on what was aligned before. Failures are retried, then reported.
        self.decoder = Decoder(samprate=ALIGN_RATE, loglevel="FATAL", cmn="batch")

    def known_words(self, text: str) -> bool:
        return all(self.decoder.lookup_word(w) is not None for w in words_for_alignment(text))

    def align(self, audio: np.ndarray, sample_rate: int, text: str) -> Phones:
        words = words_for_alignment(text)
        unknown = [w for w in words if self.decoder.lookup_word(w) is None]
        if unknown:
            raise SynthesisError(f"pocketsphinx's dictionary lacks {unknown}; the text cannot be aligned")
        r = Fraction(ALIGN_RATE, sample_rate)
        x = resample_poly(audio.astype(np.float64), r.numerator, r.denominator)
        pad = np.zeros(int(PAD_S * ALIGN_RATE))
        x = np.concatenate([pad, x / max(np.abs(x).max(), 1e-9) * 0.5, pad])
        # Digital silence (VITS pauses, the padding) makes the aligner fail on many utterances;
        # a -80 dB dither fixes most. Its seed is fixed, and a failure is retried with two others.
        error = None
        for seed in range(3):
            dithered = x + 1e-4 * np.random.default_rng(seed).standard_normal(len(x))
            try:
                return self._align_pcm((np.clip(dithered, -1, 1) * 32767).astype(np.int16).tobytes(), words, text)
            except SynthesisError as exc:
                error = exc
        raise error

    def _align_pcm(self, pcm: bytes, words: list[str], text: str) -> Phones:
        d = self.decoder
        try:
            d.set_align_text(" ".join(words))
            d.start_utt()
            d.process_raw(pcm, full_utt=True)
            d.end_utt()
            d.set_alignment()  # second pass: phone-level alignment inside the word segmentation
            d.start_utt()
            d.process_raw(pcm, full_utt=True)
            d.end_utt()
            alignment = d.get_alignment()
        except RuntimeError as exc:
            raise SynthesisError(f"pocketsphinx could not align {text!r}: {exc}") from exc
        if alignment is None:
            raise SynthesisError(f"pocketsphinx returned no alignment for {text!r}")
        return phones_from_alignment(alignment, PAD_S)

