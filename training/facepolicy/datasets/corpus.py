"""The generated corpus behind the Dataset interface: audio from wav/, ARKit weight tracks from
tracks/, expanded to template vertices when a sequence is read."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import soundfile as sf

from .base import DatasetError, Sequence, check_split

FORMAT = "facepolicy-corpus"


class CorpusDataset:
    def __init__(self, root: str | Path):
        from ..template import load_template

        self.root = Path(root)
        path = self.root / "manifest.json"
        try:
            self.manifest = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise DatasetError(f"{path}: unreadable corpus manifest ({exc}); regenerate with `facepolicy corpus`") from exc
        if self.manifest.get("format") != FORMAT:
            raise DatasetError(f"{path}: format is {self.manifest.get('format')!r}, expected {FORMAT!r}")
        self.fps = float(self.manifest["fps"])
        self.sample_rate = int(self.manifest["sample_rate"])
        self.template_asset = load_template(self.root / self.manifest["template"]["dir"])
        if len(self.template_asset.neutral) != self.manifest["template"]["head_vertex_count"]:
            raise DatasetError(f"{path}: the corpus was made for a {self.manifest['template']['head_vertex_count']}-vertex "
                               f"head but its template has {len(self.template_asset.neutral)}")
        self.template = self.template_asset.neutral
        self.lip = self.template_asset.lip
        self.upper_face = self.template_asset.upper_face
        self.voices = {v["id"]: v for v in self.manifest["voices"]}
        self.sequences = self.manifest["sequences"]

    def ids(self, split: str) -> list[str]:
        check_split(split)
        voices = set(self.manifest["splits"][split])
        return sorted(k for k, s in self.sequences.items() if s["voice"] in voices)

    def weights(self, id: str) -> tuple[np.ndarray, dict]:
        """(T, 52) float32 ARKit weights and the rest of the track file."""
        if id not in self.sequences:
            raise KeyError(f"{self.root}: no sequence {id!r}")
        path = self.root / "tracks" / f"{id}.npz"
        if not path.is_file():
            raise DatasetError(f"{path}: weight track missing (the manifest lists {id}); regenerate the corpus")
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        w = data["weights"].astype(np.float32)
        if w.ndim != 2 or w.shape[1] != len(self.template_asset.morph_names):
            raise DatasetError(f"{path}: weights have shape {w.shape}, expected (T, {len(self.template_asset.morph_names)})")
        if not np.all(np.isfinite(w)):
            raise DatasetError(f"{path}: weights contain NaN or inf")
        return w, data

    def __getitem__(self, id: str) -> Sequence:
        w, data = self.weights(id)
        meta = self.sequences[id]
        wav = self.root / "wav" / f"{id}.wav"
        if not wav.is_file():
            raise DatasetError(f"{wav}: audio missing (the manifest lists {id}); regenerate the corpus")
        audio, sr = sf.read(wav, dtype="float32", always_2d=False)
        if sr != self.sample_rate:
            raise DatasetError(f"{wav}: sample rate {sr}, the corpus is {self.sample_rate}")
        expected = int(round(len(audio) / sr * self.fps))
        if abs(expected - len(w)) > 1:
            raise DatasetError(f"{wav}: {len(audio)} samples = {expected} frames at {self.fps:g} fps, but its track has {len(w)}")
        phones = [(float(s), float(e), str(p)) for s, e, p in zip(data["phone_start"], data["phone_end"], data["phone"])]
        voice = self.voices[meta["voice"]]
        return Sequence(id=id, speaker=meta["voice"], language=voice["language"], audio=audio,
                        vertices=self.template_asset.vertices(w), phones=phones,
                        viseme_ids=data["viseme_ids"].astype(np.int64))
