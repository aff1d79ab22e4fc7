"""Real human speech for checking lip sync on real voices (never for training): the English
words that Debian's ktuberling-data ships as recordings (ball, pepperoni, umbrella, ...).

Each word is aligned to its phones with pocketsphinx, and the face is the corpus's own animation
rules applied to those real timings. The vertices are therefore a reference for *timing* (lips
closed at the real /p b m/, open at the real vowels), not captured motion."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .audio import read_mono
from .base import DatasetError, Sequence, check_split

DEFAULT_ROOT = Path("/usr/share/ktuberling/sounds/en")
THEMES = re.compile(r"^(egypt|moon|pizzeria|tv)_")
# File names that are not the spoken words.
SPELLING = {"palmtree": "palm tree", "fallingstar": "falling star", "moonwalker": "moon walker", "ufo": "u f o",
            "sphynx": "sphinx", "broccolli": "broccoli"}
SAMPLE_RATE = 16000


def word_of(stem: str) -> str:
    w = THEMES.sub("", stem)
    return SPELLING.get(w, w)


class RealWordsDataset:
    fps = 30.0
    sample_rate = SAMPLE_RATE

    def __init__(self, root: str | Path = DEFAULT_ROOT, template_dir: str | Path | None = None):
        """template_dir: the head the reference faces are animated on: a model folder (its
        template.glb) or a `facepolicy template` output folder; default the shipped model's."""
        from ..animation import SpeakerStyle, UpperFaceModel
        from ..speech.align import Aligner
        from ..template import SHIPPED_TEMPLATE, load_template

        self.root = Path(root)
        self.files = {p.stem: p for p in sorted(self.root.glob("*.ogg")) + sorted(self.root.glob("*.wav"))}
        if not self.files:
            raise DatasetError(f"{self.root}: no .ogg/.wav recordings (install the Debian package ktuberling-data)")
        template_dir = Path(template_dir) if template_dir is not None else SHIPPED_TEMPLATE
        if not (template_dir / "template.glb").is_file() or not (template_dir / "regions.json").is_file():
            raise DatasetError(
                f"{template_dir}: no template.glb + regions.json to build the real words' reference faces on; "
                "pass template_dir= a model folder (e.g. models/default) or a `facepolicy template` output folder")
        self.template_asset = load_template(template_dir)
        self.template = self.template_asset.neutral
        self.lip, self.upper_face = self.template_asset.lip, self.template_asset.upper_face
        self.aligner = Aligner()
        self.style = SpeakerStyle()
        self.upper = UpperFaceModel.from_capture(self.template_asset.capture_weights, self.template_asset.capture_fps, self.fps)
        unknown = [s for s in self.files if not self.aligner.known_words(word_of(s))]
        if unknown:
            raise DatasetError(f"{self.root}: no pronunciation for {unknown}; add their spelling to SPELLING in {__file__}")

    def ids(self, split: str) -> list[str]:
        check_split(split)
        return list(self.files) if split == "test" else []

    def __getitem__(self, id: str) -> Sequence:
        from ..animation import animate

        audio = read_mono(self.files[id], SAMPLE_RATE)
        from ..speech.base import fill_gaps

        phones = fill_gaps(self.aligner.align(audio, SAMPLE_RATE, word_of(id)), len(audio) / SAMPLE_RATE)
        weights, visemes = animate(phones, audio, SAMPLE_RATE, self.fps, self.style, self.upper, np.random.default_rng(0))
        return Sequence(id=id, speaker="ktuberling-en", language="en", audio=audio,
                        vertices=self.template_asset.vertices(weights), phones=phones, viseme_ids=visemes)
