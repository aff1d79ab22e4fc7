"""The project's own phone aligner for any language: a frame classifier over language-universal
phone classes (classes.py), trained on the synthetic corpus's exact timings (train.py), and
Viterbi forced alignment with a left-to-right HMM (viterbi.py, align.py).

    from facepolicy.aligner import load_aligner
    aligner = load_aligner()                # data/aligner/refined.pt or aligner.pt; `facepolicy aligner train` makes it
    aligner.align(audio, sample_rate, phones)   # -> [(start_s, end_s, ipa)], "" = silence

Imported lazily: `facepolicy` subcommands that do not align do not pay for torch."""
from __future__ import annotations

__all__ = ["Aligner", "AlignerError", "load_aligner", "DEFAULT_CHECKPOINT", "REFINED_CHECKPOINT"]


def __getattr__(name: str):
    if name in __all__:
        from . import align

        return getattr(align, name)
    raise AttributeError(f"module 'facepolicy.aligner' has no attribute {name!r}")
