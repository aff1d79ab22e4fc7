"""Speaker-disjoint splits. Voices of one person (the same recorded human in two engines) always
share a split. One engine is held out entirely for test, rotating with the seed, so the test
split measures generalisation to an engine's sound the model never heard; val and test also get
unseen persons of every other engine."""
from __future__ import annotations

import numpy as np

from ..speech.base import Voice
from .voices import HOLDOUT_ROTATION


def assign_splits(voices: list[Voice], seed: int, val_fraction: float = 0.1, test_fraction: float = 0.1) -> tuple[dict[str, str], str | None]:
    """{voice id: split}, held-out engine."""
    engines = sorted({v.engine for v in voices})
    candidates = [e for e in HOLDOUT_ROTATION if e in engines]
    held = candidates[seed % len(candidates)] if candidates and len(engines) > 1 else None
    rng = np.random.default_rng([seed, 7])
    person_split: dict[str, str] = {}
    for v in voices:
        if v.engine == held:
            person_split[v.person] = "test"
    engines_of: dict[str, set[str]] = {}
    for v in voices:
        engines_of.setdefault(v.person, set()).add(v.engine)
    for engine in engines:
        if engine == held:
            continue
        # Only persons this engine alone speaks with can leave train without taking another engine's voices along.
        own = sorted({v.person for v in voices if v.engine == engine and engines_of[v.person] == {engine}
                      and v.person not in person_split})
        rng.shuffle(own)
        if len(own) < 2:
            continue
        n_val = max(1, int(round(val_fraction * len(own))))
        # With an engine held out, test needs no more persons of small engines (keep them for training).
        n_test = max(1, int(round(test_fraction * len(own)))) if len(own) >= 6 or (held is None and len(own) >= 3) else 0
        for p in own[:n_val]:
            person_split[p] = "val"
        for p in own[n_val:n_val + n_test]:
            person_split[p] = "test"
    splits = {v.id: person_split.get(v.person, "train") for v in voices}
    return splits, held
