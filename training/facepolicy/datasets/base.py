"""The one dataset interface every loader implements: speech audio paired with per-frame face
vertices in the template's space. Training and evaluation code only ever see this."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

SPLITS = ("train", "val", "test")


@dataclass
class Sequence:
    id: str
    speaker: str
    language: str
    audio: np.ndarray  # float32 (S,), mono, at dataset.sample_rate
    vertices: np.ndarray  # float32 (T, V, 3), at dataset.fps, metres, template space
    phones: list[tuple[float, float, str]] | None = None  # (start_s, end_s, phone) where known
    viseme_ids: np.ndarray | None = None  # int64 (T,), indices into animation.visemes.VISEME_CLASSES


@runtime_checkable
class FaceDataset(Protocol):
    fps: float
    sample_rate: int
    template: np.ndarray  # float32 (V, 3) neutral face
    lip: np.ndarray  # int64 vertex indices of the lip region
    upper_face: np.ndarray  # int64 vertex indices of the upper face (eyes, brows, forehead)

    def ids(self, split: str) -> list[str]:
        """Sequence ids of 'train' | 'val' | 'test'; the splits never share a speaker."""
        ...

    def __getitem__(self, id: str) -> Sequence: ...


class DatasetError(ValueError):
    """A dataset folder or file is malformed; the message names the file and what to do."""


def check_split(split: str) -> None:
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
