"""MBROLA diphone voices, driven by espeak-ng's .pho output (phone + duration in ms), so every
phone's timing is the one MBROLA was told to produce."""
from __future__ import annotations

import tempfile
from pathlib import Path

import soundfile as sf

from .base import EngineUnavailable, Phones, Speech, SynthesisError, Voice, fill_gaps, require_program, run_program
from .phones import MBROLA_DATABASES, SAMPA_TO_IPA, to_ipa

MBROLA_DIR = Path("/usr/share/mbrola")


def parse_pho(text: str, database: str = "us1") -> Phones:
    """.pho lines are 'PHONE DURATION_MS [POSITION% PITCH_HZ]...'; ';' starts a comment.
    Symbols are the database's SAMPA."""
    table = {**SAMPA_TO_IPA, **MBROLA_DATABASES.get(database, {})}
    phones: Phones = []
    t = 0.0
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split(";", 1)[0].strip()
        if not line:
            continue
        fields = line.split()
        if len(fields) < 2:
            raise SynthesisError(f".pho line {n}: expected 'phone duration', got {line!r}")
        try:
            dur = float(fields[1]) / 1000.0
        except ValueError:
            raise SynthesisError(f".pho line {n}: duration {fields[1]!r} is not a number") from None
        phones.append((t, t + dur, to_ipa(fields[0], table, f"mbrola {database}")))
        t += dur
    return phones


class MbrolaEngine:
    name = "mbrola"

    def __init__(self):
        self.espeak = require_program("espeak-ng", "espeak-ng")
        self.mbrola = require_program("mbrola", "mbrola (Debian contrib/non-free)")

    def database(self, voice: Voice) -> Path:
        db = MBROLA_DIR / voice.name / voice.name
        if not db.is_file():
            raise EngineUnavailable(f"MBROLA voice {voice.name} not found at {db}: install the Debian package "
                                    f"mbrola-{voice.name} (contrib/non-free; scripts/install-system.sh)")
        return db

    def synthesize(self, text: str, voice: Voice) -> Speech:
        db = self.database(voice)
        args = [self.espeak, "-q", "-v", f"mb-{voice.name}", "-s", str(int(voice.param("rate", 165))),
                "-p", str(int(voice.param("pitch", 50))), "--pho", text]
        pho = run_program(args, f"espeak-ng --pho mb-{voice.name}")
        if pho.returncode != 0 or not pho.stdout.strip():
            raise SynthesisError(f"espeak-ng --pho for mb-{voice.name} failed: {pho.stderr.strip()}")
        with tempfile.TemporaryDirectory(prefix="facepolicy-mbrola-") as tmp:
            pho_file, wav = Path(tmp) / "x.pho", Path(tmp) / "x.wav"
            pho_file.write_text(pho.stdout)
            # -e: carry on past a missing diphone instead of aborting the utterance.
            run = run_program([self.mbrola, "-e", str(db), str(pho_file), str(wav)], f"mbrola {voice.name}")
            if run.returncode != 0 or not wav.is_file():
                raise SynthesisError(f"mbrola {voice.name} failed: {run.stderr.strip()}")
            audio, sr = sf.read(wav, dtype="float32")
        phones = parse_pho(pho.stdout, voice.name)
        end = len(audio) / sr
        # MBROLA may drop a few ms at the very end; clip timings to the audio it wrote.
        phones = [(min(s, end), min(e, end), p) for s, e, p in phones]
        return Speech(audio, sr, fill_gaps(phones, end), voice, text).check()
