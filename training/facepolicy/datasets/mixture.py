"""Several corpora drawn as one: the synthetic corpus and real recorded speech in a chosen ratio.

Every part must share the time base and the template head (the rules animate one face), so a
sequence from any part trains the same model. A part's share is the fraction of drawn training
sequences that come from it, whatever its size; within a part, sequences are drawn uniformly."""
from __future__ import annotations

import numpy as np

from .base import DatasetError, FaceDataset, Sequence, check_split


def parse_mix(spec: str) -> list[tuple[str, float]]:
    """'data/corpus-real=0.3,data/other=0.1' -> [(folder, share), ...]; shares in (0, 1)."""
    parts = []
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            continue
        folder, sep, share = item.rpartition("=")
        try:
            value = float(share)
        except ValueError:
            value = float("nan")
        if not sep or not folder or not 0 < value < 1:
            raise DatasetError(f"--data-mix {item!r}: expected FOLDER=SHARE with a share between 0 and 1, "
                               "e.g. data/corpus-real=0.3")
        parts.append((folder, value))
    if sum(share for _, share in parts) >= 1:
        raise DatasetError(f"--data-mix {spec!r}: the shares add up to 1 or more; the main --data corpus needs a share too")
    return parts


class MixtureDataset:
    """FaceDataset over named parts (names without '/'); ids are '<part>/<id>'. `draw_weights(split)` gives each id's
    probability so that the parts keep their shares."""

    def __init__(self, parts: list[tuple[str, FaceDataset, float]]):
        if not parts:
            raise ValueError("a mixture needs at least one dataset")
        names = [name for name, _, _ in parts]
        if len(set(names)) != len(names) or any("/" in n for n in names):
            raise ValueError(f"mixture part names must be unique and contain no '/': {names}")
        first_name, first, _ = parts[0]
        for name, ds, share in parts[1:]:
            if ds.fps != first.fps or ds.sample_rate != first.sample_rate:
                raise DatasetError(f"{name}: {ds.fps} fps / {ds.sample_rate} Hz, but {first_name} is "
                                   f"{first.fps} fps / {first.sample_rate} Hz; mixed corpora must share the time base")
            if ds.template.shape != first.template.shape or not np.allclose(ds.template, first.template, atol=1e-6):
                raise DatasetError(f"{name}: its template head differs from {first_name}'s; mixed corpora must be "
                                   "made for the same head")
        self.parts = {name: (ds, share) for name, ds, share in parts}
        self.fps, self.sample_rate = first.fps, first.sample_rate
        self.template, self.lip, self.upper_face = first.template, first.lip, first.upper_face

    def ids(self, split: str) -> list[str]:
        check_split(split)
        return [f"{name}/{i}" for name, (ds, _) in self.parts.items() for i in ds.ids(split)]

    def draw_weights(self, split: str) -> np.ndarray:
        """Probability of each id of ids(split): a part's share spread evenly over its ids; parts
        without sequences in the split give their share to the others."""
        counts = {name: len(ds.ids(split)) for name, (ds, _) in self.parts.items()}
        total = sum(share for name, (_, share) in self.parts.items() if counts[name])
        weights = [share / total / counts[name] for name, (ds, share) in self.parts.items() for _ in range(counts[name])]
        return np.asarray(weights, np.float64)

    def __getitem__(self, id: str) -> Sequence:
        name, _, inner = id.partition("/")
        if name not in self.parts:
            raise KeyError(id)
        seq = self.parts[name][0][inner]
        seq.id = id
        return seq


def open_mixture(main: str, spec: str) -> MixtureDataset:
    """The main corpus plus the --data-mix parts; the main one takes the share the others leave.
    Parts are named by their folder's last component."""
    from pathlib import Path

    from .open import open_dataset

    extra = parse_mix(spec)
    folders = [(main, 1 - sum(share for _, share in extra)), *extra]
    names = [Path(folder).name for folder, _ in folders]
    if len(set(names)) != len(names):
        raise DatasetError(f"--data {main} --data-mix {spec}: two corpora share a folder name ({names}); "
                           "rename one, the name prefixes its sequence ids")
    return MixtureDataset([(name, open_dataset(folder), share) for name, (folder, share) in zip(names, folders)])
