"""VOCASET and BIWI in the layout of the FaceFormer/CodeTalker releases:

    ROOT/wav/<subject>_<sentence>.wav
    ROOT/vertices_npy/<subject>_<sentence>.npy   (T, V*3) float, metres
    ROOT/templates.pkl                           {subject: (V, 3)}
    ROOT/regions/lve.txt, ROOT/regions/fdd.txt   optional lip / upper-face vertex indices

VOCASET is captured at 60 fps and read at 30 by taking every second frame ([::2], as FaceFormer
does); BIWI is 25 fps. Splits are by subject (FaceFormer's subject lists)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .audio import read_mono
from .base import DatasetError, Sequence, check_split
from .restricted_pickle import load_pickle

LAYOUTS = {
    "vocaset": {
        "vertices": 5023, "fps": 30.0, "stride": 2, "language": "en",
        "splits": {
            "train": ["FaceTalk_170728_03272_TA", "FaceTalk_170904_00128_TA", "FaceTalk_170725_00137_TA",
                      "FaceTalk_170915_00223_TA", "FaceTalk_170811_03274_TA", "FaceTalk_170913_03279_TA",
                      "FaceTalk_170904_03276_TA", "FaceTalk_170912_03278_TA"],
            "val": ["FaceTalk_170811_03275_TA", "FaceTalk_170908_03277_TA"],
            "test": ["FaceTalk_170809_00138_TA", "FaceTalk_170731_00024_TA"],
        },
    },
    "biwi": {
        "vertices": 23370, "fps": 25.0, "stride": 1, "language": "en",
        # FaceFormer trains on six subjects and tests unseen ones (its "Test-B"); we keep two of the
        # unseen subjects for validation so that every split is speaker-disjoint.
        "splits": {
            "train": ["F2", "F3", "F4", "M3", "M4", "M5"],
            "val": ["F1", "M1"],
            "test": ["F5", "F6", "F7", "F8", "M2", "M6"],
        },
    },
}
SAMPLE_RATE = 16000


class FaceFormerDataset:
    def __init__(self, root: str | Path, kind: str):
        if kind not in LAYOUTS:
            raise ValueError(f"unknown layout {kind!r}; expected vocaset or biwi")
        self.root, self.kind = Path(root), kind
        layout = LAYOUTS[kind]
        self.fps = layout["fps"]
        self.sample_rate = SAMPLE_RATE
        self.stride = layout["stride"]
        self.n_vertices = layout["vertices"]
        wav_dir, vert_dir, tpl = self.root / "wav", self.root / "vertices_npy", self.root / "templates.pkl"
        for p in (wav_dir, vert_dir, tpl):
            if not p.exists():
                raise DatasetError(f"{p}: missing; a {kind} folder needs wav/, vertices_npy/ and templates.pkl")
        raw = load_pickle(tpl)
        if not isinstance(raw, dict) or not raw:
            raise DatasetError(f"{tpl}: expected a dict of subject -> template vertices, got {type(raw).__name__}")
        self.templates: dict[str, np.ndarray] = {}
        for subject, verts in raw.items():
            v = np.asarray(verts, dtype=np.float32).reshape(-1, 3)
            if len(v) != self.n_vertices:
                raise DatasetError(f"{tpl}: template of {subject} has {len(v)} vertices, {kind} has {self.n_vertices}")
            if not np.all(np.isfinite(v)):
                raise DatasetError(f"{tpl}: template of {subject} contains NaN or inf")
            self.templates[str(subject)] = v

        wavs = {p.stem: p for p in wav_dir.glob("*.wav")}
        verts = {p.stem: p for p in vert_dir.glob("*.npy")}
        only_wav, only_npy = sorted(set(wavs) - set(verts)), sorted(set(verts) - set(wavs))
        if only_wav or only_npy:
            detail = "; ".join(filter(None, [
                f"wav without vertices: {', '.join(str(wavs[s]) for s in only_wav[:5])}" if only_wav else "",
                f"vertices without wav: {', '.join(str(verts[s]) for s in only_npy[:5])}" if only_npy else ""]))
            raise DatasetError(f"{self.root}: unmatched wav/vertex pairs ({detail}); every sequence needs both files")
        self.files = {stem: (wavs[stem], verts[stem]) for stem in sorted(wavs)}
        self.subject_of = {stem: self._subject(stem) for stem in self.files}
        split_of = {s: split for split, subjects in layout["splits"].items() for s in subjects}
        # Subjects outside the published lists (other releases) go to train, never silently away.
        self.split_of = {stem: split_of.get(subj, "train") for stem, subj in self.subject_of.items()}
        mean_template = np.mean(np.stack(list(self.templates.values())), axis=0)
        self.template = mean_template.astype(np.float32)
        self.lip, self.upper_face, self.region_method = self._regions()

    def _subject(self, stem: str) -> str:
        matches = [s for s in self.templates if stem == s or stem.startswith(s + "_")]
        if not matches:
            raise DatasetError(f"{self.files[stem][1]}: no template in templates.pkl for its subject "
                               f"(known: {', '.join(sorted(self.templates))})")
        return max(matches, key=len)

    def _regions(self) -> tuple[np.ndarray, np.ndarray, str]:
        files = [self.root / "regions" / "lve.txt", self.root / "regions" / "fdd.txt"]
        if all(f.is_file() for f in files):
            out = []
            for f in files:
                idx = np.array([int(x) for x in f.read_text().replace(",", " ").split()], dtype=np.int64)
                if idx.size == 0 or idx.min() < 0 or idx.max() >= self.n_vertices:
                    raise DatasetError(f"{f}: vertex indices must lie in [0, {self.n_vertices})")
                out.append(idx)
            return out[0], out[1], "regions/lve.txt and regions/fdd.txt"
        # Without the release's region files: lips are the most mobile vertices of the lower face,
        # the upper face is the top third by height (y up in both datasets).
        t = self.template
        y = t[:, 1]
        lo, hi = np.percentile(y, 5), np.percentile(y, 95)
        upper = np.flatnonzero(y > lo + (hi - lo) * 2 / 3)
        train = [s for s in self.files if self.split_of[s] == "train"][:8] or list(self.files)[:8]
        motion = np.zeros(len(t))
        for stem in train:
            v = self._vertices(stem)
            motion += np.linalg.norm(v - v.mean(0), axis=2).mean(0)
        lower = y < lo + (hi - lo) / 2
        cut = np.percentile(motion[lower], 95)
        lip = np.flatnonzero(lower & (motion >= cut))
        return lip, upper, "derived: lip = 5% most mobile lower-face vertices, upper_face = top third by height"

    def ids(self, split: str) -> list[str]:
        check_split(split)
        return [s for s in self.files if self.split_of[s] == split]

    def _vertices(self, stem: str) -> np.ndarray:
        path = self.files[stem][1]
        try:
            v = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise DatasetError(f"{path}: unreadable vertex file ({exc})") from exc
        if v.ndim not in (2, 3) or v.size % (self.n_vertices * 3) or v.shape[0] == 0:
            raise DatasetError(f"{path}: shape {v.shape} is not (T, {self.n_vertices * 3}) for {self.kind}")
        v = v.reshape(v.shape[0], -1, 3)
        if v.shape[1] != self.n_vertices:
            raise DatasetError(f"{path}: {v.shape[1]} vertices per frame, {self.kind} has {self.n_vertices}")
        if not np.all(np.isfinite(v)):
            bad = int(np.flatnonzero(~np.isfinite(v).all(axis=(1, 2)))[0])
            raise DatasetError(f"{path}: NaN or inf vertices (first at frame {bad})")
        return v[:: self.stride].astype(np.float32)

    def __getitem__(self, id: str) -> Sequence:
        if id not in self.files:
            raise KeyError(f"{self.root}: no sequence {id!r}")
        audio = read_mono(self.files[id][0], SAMPLE_RATE)
        vertices = self._vertices(id)
        return Sequence(id=id, speaker=self.subject_of[id], language=LAYOUTS[self.kind]["language"],
                        audio=audio, vertices=vertices, phones=None, viseme_ids=None)
