"""Opening a dataset folder: which layout it holds, and the loader for it."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .base import DatasetError, FaceDataset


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
