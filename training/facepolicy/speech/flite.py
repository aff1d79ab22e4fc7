"""flite (CMU Flite): `-psdur` prints every phone with its end time."""
from __future__ import annotations

import tempfile
from pathlib import Path

import soundfile as sf

from .base import EngineUnavailable, Phones, Speech, SynthesisError, Voice, fill_gaps, require_program, run_program
from .phones import ARPABET_TO_IPA, to_ipa


def parse_psdur(text: str) -> Phones:
    """'pau:0.193 b:0.217 aa:0.428 ...' (phone:end_seconds) -> (start, end, IPA) segments."""
    phones: Phones = []
    t = 0.0
    for token in text.split():
        phone, sep, end = token.rpartition(":")
        if not sep or not phone:
            raise SynthesisError(f"flite -psdur: expected 'phone:end', got {token!r}")
        try:
            e = float(end)
        except ValueError:
            raise SynthesisError(f"flite -psdur: end time {end!r} in {token!r} is not a number") from None
        if e < t - 1e-6:
            raise SynthesisError(f"flite -psdur: end times go backwards at {token!r}")
        phones.append((t, e, to_ipa(phone, ARPABET_TO_IPA, "flite")))
        t = e
    return phones


class FliteEngine:
    name = "flite"

    def __init__(self):
        self.flite = require_program("flite", "flite")
        listed = run_program([self.flite, "-lv"], "flite").stdout
        self.voices = set(listed.split(":", 1)[-1].split())

    def synthesize(self, text: str, voice: Voice) -> Speech:
        if voice.name not in self.voices:
            raise EngineUnavailable(f"flite has no voice {voice.name!r} (has {sorted(self.voices)}); install the Debian package flite")
        with tempfile.TemporaryDirectory(prefix="facepolicy-flite-") as tmp:
            wav = Path(tmp) / "x.wav"
            args = [self.flite, "-voice", voice.name, "--setf", f"duration_stretch={voice.param('stretch', 1.0):g}"]
            if "f0" in dict(voice.params):
                args += ["--setf", f"int_f0_target_mean={voice.param('f0', 100):g}"]
            run = run_program(args + ["-psdur", "-t", text, "-o", str(wav)], f"flite {voice.name}")
            if run.returncode != 0 or not wav.is_file():
                raise SynthesisError(f"flite {voice.name} failed: {run.stderr.strip()}")
            audio, sr = sf.read(wav, dtype="float32")
        phones = parse_psdur(run.stdout)
        return Speech(audio, sr, fill_gaps(phones, len(audio) / sr), voice, text).check()
