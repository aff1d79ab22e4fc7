"""Festival: one process synthesizes a batch of utterances; `utt.save.segs` gives each
segment's end time."""
from __future__ import annotations

import tempfile
from pathlib import Path

import soundfile as sf

from .base import EngineUnavailable, Phones, Speech, SynthesisError, Voice, fill_gaps, require_program, run_program
from .phones import ARPABET_TO_IPA, MRPA_EXTRA, to_ipa

VOICE_PACKAGES = {"kal_diphone": "festvox-kallpc16k", "cmu_us_slt_arctic_hts": "festvox-us-slt-hts",
                  "ked_diphone": "festvox-kdlpc16k", "rab_diphone": "festvox-rablpc16k"}
# US voices print (radio) ARPAbet; British ones the MRPA set, which spells some vowels differently
# ('uh' is the vowel of "cup" in MRPA, of "book" in ARPAbet).
MRPA_VOICES = {"rab_diphone"}
ARPABET_TABLE = {**MRPA_EXTRA, **ARPABET_TO_IPA}
MRPA_TABLE = {**ARPABET_TO_IPA, **MRPA_EXTRA}


def parse_segs(text: str, mrpa: bool = False) -> Phones:
    """Festival's xlabel segment file: a header ending in '#', then 'END_TIME COLOUR PHONE' lines."""
    table = MRPA_TABLE if mrpa else ARPABET_TABLE
    lines = text.splitlines()
    try:
        body = lines[lines.index("#") + 1:]
    except ValueError:
        raise SynthesisError("festival segs: no '#' header line") from None
    phones: Phones = []
    t = 0.0
    for line in body:
        fields = line.split()
        if not fields:
            continue
        if len(fields) < 3:
            raise SynthesisError(f"festival segs: expected 'end colour phone', got {line!r}")
        e = float(fields[0])
        phones.append((t, e, to_ipa(fields[2], table, "festival")))
        t = e
    return phones


def _scheme_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


class FestivalEngine:
    name = "festival"

    def __init__(self):
        self.festival = require_program("festival", "festival")

    def synthesize_many(self, texts: list[str], voice: Voice) -> list[Speech]:
        with tempfile.TemporaryDirectory(prefix="facepolicy-festival-") as tmp:
            tmpd = Path(tmp)
            script = [f"(voice_{voice.name})", f"(Parameter.set 'Duration_Stretch {voice.param('stretch', 1.0):g})"]
            for i, text in enumerate(texts):
                script += [f"(set! u (Utterance Text {_scheme_string(text)}))", "(utt.synth u)",
                           f'(utt.save.wave u "{tmpd}/{i}.wav" \'riff)', f'(utt.save.segs u "{tmpd}/{i}.segs")']
            (tmpd / "run.scm").write_text("\n".join(script) + "\n")
            run = run_program([self.festival, "-b", str(tmpd / "run.scm")], f"festival {voice.name}")
            if f"voice_{voice.name}" in run.stderr and ("unbound variable" in run.stderr or "not defined" in run.stderr):
                raise EngineUnavailable(f"festival has no voice {voice.name}: install the Debian package "
                                        f"{VOICE_PACKAGES.get(voice.name, 'festvox-*')}")
            out = []
            for i, text in enumerate(texts):
                wav, segs = tmpd / f"{i}.wav", tmpd / f"{i}.segs"
                if not wav.is_file() or not segs.is_file():
                    raise SynthesisError(f"festival {voice.name} wrote no output for {text!r}: {run.stderr.strip()[-300:]}")
                audio, sr = sf.read(wav, dtype="float32")
                if audio.ndim > 1:
                    audio = audio.mean(axis=1)
                phones = parse_segs(segs.read_text(), mrpa=voice.name in MRPA_VOICES)
                out.append(Speech(audio, sr, fill_gaps(phones, len(audio) / sr), voice, text).check())
            return out

    def synthesize(self, text: str, voice: Voice) -> Speech:
        return self.synthesize_many([text], voice)[0]
