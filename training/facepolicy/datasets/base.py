"""The one dataset interface every loader implements: speech audio paired with per-frame face
vertices in the template's space. Training and evaluation code only ever see this."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

SPLITS = ("train", "val", "test")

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


@dataclass
class Sequence:
    id: str
    speaker: str
    language: str
    audio: np.ndarray  # float32 (S,), mono, at dataset.sample_rate
    vertices: np.ndarray  # float32 (T, V, 3), at dataset.fps, metres, template space
    phones: list[tuple[float, float, str]] | None = None  # (start_s, end_s, phone) where known
    viseme_ids: np.ndarray | None = None  # int64 (T,), indices into VISEME_CLASSES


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


def detect_kind(root: Path) -> str:
    """Which layout a folder holds: our corpus has a manifest.json with format 'facepolicy-corpus';
    the FaceFormer/CodeTalker releases have wav/, vertices_npy/ and templates.pkl, and VOCASET and
    BIWI are told apart by the vertex count of their templates (FLAME 5023, BIWI 23370)."""
    if (root / "manifest.json").is_file():
        return "facepolicy"
    if (root / "templates.pkl").is_file() and (root / "vertices_npy").is_dir():
        from .restricted_pickle import load_pickle

        templates = load_pickle(root / "templates.pkl")
        counts = {int(np.asarray(v).reshape(-1, 3).shape[0]) for v in dict(templates).values()}
        if counts == {5023}:
            return "vocaset"
        if counts == {23370}:
            return "biwi"
        raise DatasetError(
            f"{root / 'templates.pkl'}: template vertex counts {sorted(counts)} match neither VOCASET "
            "(5023) nor BIWI (23370); pass kind='vocaset' or kind='biwi' explicitly")
    if any(root.glob("*.ogg")):
        return "realwords"  # recordings without face data: real voices for checking (realwords.py)
    raise DatasetError(
        f"{root}: not a dataset folder (expected manifest.json of a facepolicy corpus, or wav/, "
        "vertices_npy/ and templates.pkl of the VOCASET/BIWI layout)")


def open_dataset(root: str | Path, kind: str = "auto") -> FaceDataset:
    """Open a dataset folder: 'facepolicy' (our generated corpus), 'vocaset' or 'biwi'; also
    'realwords', real recorded words for checking lip sync on real voices (test split only)."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset folder does not exist")
    if kind == "auto":
        kind = detect_kind(root)
    if kind == "facepolicy":
        from .corpus import CorpusDataset

        return CorpusDataset(root)
    if kind in ("vocaset", "biwi"):
        from .faceformer import FaceFormerDataset

        return FaceFormerDataset(root, kind)
    if kind == "realwords":
        from .realwords import RealWordsDataset

        return RealWordsDataset(root)
    raise ValueError(f"unknown dataset kind {kind!r}; expected auto, facepolicy, vocaset, biwi or realwords")
