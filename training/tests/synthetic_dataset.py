"""A tiny in-memory FaceDataset with a learnable audio -> face relation (voiced bursts open the
jaw, silence closes it), for the training tests, which must not depend on a generated corpus."""
from __future__ import annotations

import numpy as np

from facepolicy.datasets.base import Sequence, check_split


def bursts(rng: np.random.Generator, seconds: float, sample_rate: int, fps: float):
    """Audio of voiced syllables with random timing, and the per-frame openness that goes with it."""
    n = int(seconds * sample_rate)
    t = np.arange(n) / sample_rate
    frames = int(np.ceil(n * fps / sample_rate))
    env = np.zeros(n)
    open_track = np.zeros(frames)
    pos = rng.uniform(0.1, 0.3)
    while pos < seconds - 0.3:
        dur = rng.uniform(0.12, 0.3)
        amp = rng.uniform(0.4, 1.0)
        mask = (t >= pos) & (t < pos + dur)
        env[mask] = amp * np.sin(np.pi * (t[mask] - pos) / dur)
        ft = np.arange(frames) / fps
        fmask = (ft >= pos) & (ft < pos + dur)
        open_track[fmask] = amp * np.sin(np.pi * (ft[fmask] - pos) / dur)
        pos += dur + rng.uniform(0.05, 0.4)
    f0 = rng.uniform(90, 220)
    phase = 2 * np.pi * f0 * t
    voice = sum(np.sin(k * phase) / k for k in range(1, 10))
    audio = 0.3 * voice * env + 0.003 * rng.standard_normal(n)
    return audio.astype(np.float32), open_track.astype(np.float32)


class SyntheticDataset:
    fps = 30.0
    sample_rate = 16000

    def __init__(self, template, n_train: int = 8, n_val: int = 2, n_test: int = 2, seconds: float = 2.0, seed: int = 0):
        """template: a facepolicy.template.Template (neutral, morph_deltas, lip, upper_face)."""
        self.template = template.neutral.astype(np.float32)
        self.lip, self.upper_face = template.lip, template.upper_face
        jaw = template.morph_names.index("jawOpen")
        self._jaw = template.morph_deltas[jaw]
        rng = np.random.default_rng(seed)
        self._items: dict[str, Sequence] = {}
        self._splits: dict[str, list[str]] = {"train": [], "val": [], "test": []}
        for split, count in (("train", n_train), ("val", n_val), ("test", n_test)):
            for i in range(count):
                audio, w = bursts(rng, seconds, self.sample_rate, self.fps)
                vertices = self.template[None] + 0.6 * w[:, None, None] * self._jaw[None]
                visemes = np.where(w > 0.2, 10, 0).astype(np.int64)
                sid = f"{split}-{i}"
                self._items[sid] = Sequence(sid, f"spk-{split}-{i}", "en", audio, vertices.astype(np.float32),
                                            None, visemes)
                self._splits[split].append(sid)

    def ids(self, split: str) -> list[str]:
        check_split(split)
        return list(self._splits[split])

    def __getitem__(self, sid: str) -> Sequence:
        return self._items[sid]
