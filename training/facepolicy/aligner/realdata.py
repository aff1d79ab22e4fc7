"""Real recorded speech for checking and refining the aligner, from Debian packages (see
shared/REAL-SPEECH.md; none of its reserved sources): festvox-ru (Russian, one male speaker,
with the voice's own phone labels) and the Asterisk core prompts (en, es, fr, it, ru, 16 kHz
G.722, with their texts). Packages are taken from data/cache/realspeech/debs (fetched there with
`apt-get download` when missing) and unpacked under data/aligner/sources."""
from __future__ import annotations

import gzip
import re
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import soundfile as sf

from ..realspeech.sources import FESTVOX_ROOT, FESTVOX_RU_TO_IPA
from .align import REPO, to_16k

DEBS = REPO / "data" / "cache" / "realspeech" / "debs"
SOURCES = REPO / "data" / "aligner" / "sources"
# 16 kHz WAVs `facepolicy realspeech convert` made (silence at the ends trimmed): read when there,
# since decoding each G.722 file with ffmpeg is slow on a busy machine.
CONVERTED = REPO / "data" / "cache" / "realspeech" / "converted"
ASTERISK_VOICES = {"en": "en_US_f_Allison", "es": "es_MX_f_Allison", "fr": "fr_CA_f_June", "it": "it_IT_m_Carlo",
                   "ru": "ru_RU_f_IvrvoiceRU"}
ESPEAK_VOICE = {"en": "en-us", "es": "es", "fr": "fr", "it": "it", "ru": "ru"}


@dataclass
class RealUtterance:
    id: str
    language: str  # espeak-ng voice
    audio: np.ndarray  # float32 16 kHz
    text: str
    reference: list[tuple[float, float, str]] | None = None  # shipped phone labels in IPA, if any
    extra: dict = field(default_factory=dict)


def unpacked(package: str) -> Path:
    """The unpacked tree of a Debian package (cached)."""
    root = SOURCES / package
    if (root / ".complete").is_file():
        return root
    debs = sorted(DEBS.glob(f"{package}_*.deb"))
    if not debs:
        DEBS.mkdir(parents=True, exist_ok=True)
        res = subprocess.run(["apt-get", "download", package], cwd=DEBS, capture_output=True, text=True)
        debs = sorted(DEBS.glob(f"{package}_*.deb"))
        if res.returncode != 0 or not debs:
            raise RuntimeError(f"apt-get download {package} failed ({(res.stderr or res.stdout).strip()[-200:]}); "
                               "run `apt-get update`, with the contrib/non-free sources of scripts/install-system.sh")
    tmp = root.with_name(package + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    subprocess.run(["dpkg-deb", "-x", str(debs[-1]), str(tmp)], check=True)
    (tmp / ".complete").write_text(debs[-1].name)
    shutil.rmtree(root, ignore_errors=True)
    tmp.replace(root)
    return root


def parse_lab(text: str) -> list[tuple[float, float, str]]:
    """xwaves .lab: a header up to '#', then `end_time colour phone` lines -> [(start, end, phone)]."""
    lines = [ln.strip() for ln in text.splitlines()]
    if "#" in lines:
        lines = lines[lines.index("#") + 1:]
    out, t = [], 0.0
    for line in lines:
        parts = line.split()
        if len(parts) >= 3:
            out.append((t, float(parts[0]), parts[2]))
            t = float(parts[0])
    return out


def festvox_ru(limit: int | None = None) -> list[RealUtterance]:
    """festvox-ru's 620 utterances with their phone labels in IPA."""
    base = unpacked("festvox-ru") / FESTVOX_ROOT
    texts = {m.group(1): m.group(2).replace("+", "") for m in
             re.finditer(r'\(\s*(\S+)\s+"((?:[^"\\]|\\.)*)"\s*\)', (base / "etc/txt.done.data").read_text(encoding="utf-8"))}
    out = []
    for utt in sorted(texts)[:limit]:
        wav, lab = base / "wav" / f"{utt}.wav", base / "lab" / f"{utt}.lab"
        if not (wav.is_file() and lab.is_file()):
            continue
        audio, sr = sf.read(wav, dtype="float32", always_2d=False)
        ref = [(s, e, FESTVOX_RU_TO_IPA[p]) for s, e, p in parse_lab(lab.read_text())]
        out.append(RealUtterance(utt, "ru", to_16k(audio, sr), texts[utt], ref))
    return out


def decode_g722(path: Path) -> np.ndarray:
    res = subprocess.run(["ffmpeg", "-v", "error", "-f", "g722", "-i", str(path), "-f", "s16le", "-ac", "1", "-ar", "16000", "-"],
                         capture_output=True, check=True)
    return np.frombuffer(res.stdout, np.int16).astype(np.float32) / 32768.0


def asterisk(lang: str, limit: int | None = None, min_words: int = 1) -> list[RealUtterance]:
    """The Asterisk core prompts of one language: audio and text (bracketed descriptions dropped)."""
    audio_root = unpacked(f"asterisk-core-sounds-{lang}-g722") / "usr/share/asterisk/sounds" / ASTERISK_VOICES[lang]
    doc = unpacked(f"asterisk-core-sounds-{lang}") / f"usr/share/doc/asterisk-core-sounds-{lang}/core-sounds-{lang}.txt.gz"
    texts = {}
    for line in gzip.open(doc, "rt", encoding="utf-8", errors="replace").read().lstrip("\ufeff").splitlines():
        if line.startswith(";") or ":" not in line:
            continue
        name, _, said = line.partition(":")
        said = " ".join(re.sub(r"\[[^\]]*\]", " ", said).split())
        if name.strip() and re.search(r"\w", said) and len(said.split()) >= min_words:
            texts[name.strip()] = said
    out = []
    for name in sorted(texts):
        f = audio_root / f"{name}.g722"
        wav = CONVERTED / f"asterisk-{lang}" / (re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") + ".wav")
        if wav.is_file():
            audio, sr = sf.read(wav, dtype="float32", always_2d=False)
            out.append(RealUtterance(f"asterisk-{lang}/{name}", ESPEAK_VOICE[lang], to_16k(audio, sr), texts[name]))
        elif f.is_file():
            out.append(RealUtterance(f"asterisk-{lang}/{name}", ESPEAK_VOICE[lang], decode_g722(f), texts[name]))
            if limit is not None and len(out) >= limit:
                break
    return out
