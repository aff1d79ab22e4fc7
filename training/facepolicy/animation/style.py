"""Per-speaker articulation style: every voice moves its face a little differently, so the model
sees a spread of styles (as in VOCASET's twelve speakers) rather than one synthetic face."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class SpeakerStyle:
    articulation: float = 1.0  # scales every mouth shape
    jaw: float = 1.0  # extra scale on jaw opening
    jaw_loudness: float = 0.75  # how much loudness modulates the jaw (0: not at all)
    rounding: float = 1.0  # scale on funnel/pucker
    spread: float = 1.0  # scale on stretch/smile of spread vowels
    smile_bias: float = 0.0  # constant smile
    asymmetry: float = 0.0  # >0: left side moves more
    blink_rate: float = 15.0  # blinks per minute
    brow_activity: float = 0.25  # fraction of the capture clip's brow variation
    brow_raise_prob: float = 0.2  # chance that a loud onset raises the brows

    @classmethod
    def sample(cls, rng: np.random.Generator) -> "SpeakerStyle":
        return cls(
            articulation=float(rng.uniform(0.8, 1.2)),
            jaw=float(rng.uniform(0.85, 1.15)),
            jaw_loudness=float(rng.uniform(0.5, 1.0)),
            rounding=float(rng.uniform(0.75, 1.3)),
            spread=float(rng.uniform(0.75, 1.3)),
            smile_bias=float(rng.uniform(0.0, 0.22)),
            asymmetry=float(rng.uniform(-0.25, 0.25)),
            blink_rate=float(rng.uniform(8.0, 22.0)),
            brow_activity=float(rng.uniform(0.1, 0.4)),
            brow_raise_prob=float(rng.uniform(0.05, 0.35)),
        )

    def to_dict(self) -> dict:
        return {k: round(v, 4) for k, v in asdict(self).items()}
