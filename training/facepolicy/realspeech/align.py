"""Phone timings for the converted utterances.

English: the corpus's pocketsphinx aligner (`speech/align.py`, words then phones), on the text
with numbers and keys spelled out. Other languages: the transcript's phones from espeak-ng
(`phones.transcript_phones`) timed by the project's any-language aligner
(`facepolicy.aligner.load_aligner()`, `align(audio, sample_rate, phones)`), where it exists.

Results per (aligner, source) are kept in `aligned/<aligner>/<source>.json`; while a source is
in progress they are appended to `<source>.jsonl.partial` (one complete line per utterance: an
interrupted run resumes after its last complete line) and renamed when the source is done."""
from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path

import numpy as np
import soundfile as sf

from .convert import converted_dir, require_records, write_text_atomic
from .sources import Source

ALIGNERS = ("pocketsphinx", "project")

_ONES = "zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen sixteen " \
        "seventeen eighteen nineteen".split()
_TENS = "_ _ twenty thirty forty fifty sixty seventy eighty ninety".split()
_SYMBOLS = {"#": " pound ", "*": " star ", "%": " percent ", "&": " and ", "@": " at ", "+": " plus "}


def english_number(n: int) -> str:
    if n < 20:
        return _ONES[n]
    if n < 100:
        return _TENS[n // 10] + ("" if n % 10 == 0 else " " + _ONES[n % 10])
    if n < 1000:
        return _ONES[n // 100] + " hundred" + ("" if n % 100 == 0 else " " + english_number(n % 100))
    if n < 1_000_000:
        return english_number(n // 1000) + " thousand" + ("" if n % 1000 == 0 else " " + english_number(n % 1000))
    return " ".join(_ONES[int(d)] for d in str(n))


def english_words(text: str) -> str:
    """Text as an English speaker reads it, for a dictionary aligner: numbers spelled ('28.8' ->
    'twenty eight point eight', '3D' -> 'three D'), key symbols named ('#' -> 'pound')."""
    for sym, word in _SYMBOLS.items():
        text = text.replace(sym, word)

    def number(m: re.Match) -> str:
        whole, frac = m.group(1), m.group(2)
        # Up to three digits as a number; extensions and passwords (1234, 8500) digit by digit.
        said = english_number(int(whole)) if len(whole) <= 3 else " ".join(_ONES[int(d)] for d in whole)
        if frac:
            said += " point " + " ".join(_ONES[int(d)] for d in frac)
        return f" {said} "

    text = re.sub(r"(\d+)(?:\.(\d+))?", number, text)
    return " ".join(text.split())


def is_english(language: str) -> bool:
    return language == "en" or language.startswith("en-")


def aligner_for(language: str, choice: str, project_available: bool) -> str | None:
    """Which aligner times a language: 'pocketsphinx', 'project' or None (not alignable now)."""
    if choice == "pocketsphinx":
        return "pocketsphinx" if is_english(language) else None
    if choice == "project":
        return "project" if project_available else None
    return "pocketsphinx" if is_english(language) else ("project" if project_available else None)


def project_checkpoint() -> Path | None:
    """The checkpoint `facepolicy.aligner.load_aligner()` loads: the refined one where refinement
    made it, else the trained one; None without the package or a checkpoint."""
    try:
        from .. import aligner as project
    except ImportError:
        return None
    for name in ("REFINED_CHECKPOINT", "DEFAULT_CHECKPOINT"):
        path = getattr(project, name, None) if name in getattr(project, "__all__", [name]) else None
        if path is not None and Path(path).is_file():
            return Path(path)
    return None


def project_aligner_available() -> bool:
    """The project's any-language aligner (facepolicy.aligner) exists and has a trained checkpoint."""
    return project_checkpoint() is not None


# espeak-ng's English IPA -> the ARPAbet of pocketsphinx's en-us model, for words its dictionary lacks.
IPA_TO_ARPABET = {
    "ɐ": "AH", "ə": "AH", "ʌ": "AH", "æ": "AE", "a": "AE", "ɑ": "AA", "ɑː": "AA", "ɒ": "AA", "ɔ": "AO", "ɔː": "AO",
    "ɛ": "EH", "e": "EH", "ɪ": "IH", "ᵻ": "IH", "i": "IY", "iː": "IY", "ʊ": "UH", "u": "UW", "uː": "UW",
    "ɚ": "ER", "ɜ": "ER", "ɜː": "ER", "eɪ": "EY", "aɪ": "AY", "ɔɪ": "OY", "aʊ": "AW", "oʊ": "OW", "əʊ": "OW", "o": "OW",
    "p": "P", "b": "B", "t": "T", "d": "D", "k": "K", "ɡ": "G", "g": "G", "ɾ": "T", "ʔ": "T", "tʃ": "CH", "dʒ": "JH",
    "f": "F", "v": "V", "θ": "TH", "ð": "DH", "s": "S", "z": "Z", "ʃ": "SH", "ʒ": "ZH", "h": "HH", "m": "M",
    "n": "N", "n̩": "N", "ŋ": "NG", "l": "L", "l̩": "L", "ɹ": "R", "r": "R", "j": "Y", "w": "W",
}


def arpabet_of(phones: list[str]) -> list[str] | None:
    """espeak-ng IPA phones of one word -> ARPAbet; r-coloured vowels ('ɑːɹ', 'ɪə') split into
    their parts. None if a phone has no ARPAbet counterpart."""
    out = []
    for p in phones:
        if p in IPA_TO_ARPABET:
            out.append(IPA_TO_ARPABET[p])
            continue
        parts, rest = [], p
        while rest:
            for n in (2, 1):
                if rest[:n] in IPA_TO_ARPABET:
                    parts.append(IPA_TO_ARPABET[rest[:n]])
                    rest = rest[n:]
                    break
            else:
                return None
        out.extend(parts)
    return out or None


class _Pocketsphinx:
    def __init__(self):
        from importlib.metadata import version

        from ..speech.align import Aligner

        self.aligner = Aligner()
        self.added: dict[str, str] = {}
        self.identity = f"pocketsphinx {version('pocketsphinx')}"

    def _add_unknown_words(self, text: str, language: str) -> None:
        """Words pocketsphinx's dictionary lacks ('unmute', 'Waldo's') get espeak-ng's pronunciation."""
        from ..speech.align import words_for_alignment
        from .phones import transcript_phones

        d = self.aligner.decoder
        for w in words_for_alignment(text):
            if d.lookup_word(w) is not None:
                continue
            phones = [p for p in transcript_phones(w, language if is_english(language) else "en-us") if p]
            arpa = arpabet_of(phones)
            if arpa:
                d.add_word(w, " ".join(arpa), True)
                self.added[w] = " ".join(arpa)

    def __call__(self, audio: np.ndarray, sr: int, text: str, language: str):
        words = english_words(text)
        self._add_unknown_words(words, language)
        return self.aligner.align(audio, sr, words)


class _Project:
    def __init__(self):
        import hashlib

        from ..aligner import load_aligner

        path = project_checkpoint()
        self.aligner = load_aligner(path)
        # Alignments by another checkpoint are stale: a retrained or refined aligner re-aligns everything.
        self.identity = "facepolicy.aligner " + hashlib.sha256(path.read_bytes()).hexdigest()[:16]

    def __call__(self, audio: np.ndarray, sr: int, text: str, language: str):
        from .phones import transcript_phones

        return self.aligner.align(audio, sr, transcript_phones(text, language))


def aligned_path(cache: Path, aligner: str, source: Source) -> Path:
    return cache / "aligned" / aligner / f"{source.name}.json"


def load_alignments(cache: Path, aligner: str, source: Source) -> dict | None:
    path = aligned_path(cache, aligner, source)
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def _read_partial(path: Path) -> dict[str, dict]:
    done = {}
    if path.is_file():
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                break  # the line an interruption cut off: redone
            done[row["id"]] = row
    return done


def align_source(source: Source, cache: Path, aligner: str, records: list[dict], align_fn, log=print,
                 retry_failed: bool = False) -> dict:
    """Align every record of `source` (those in `records`) with `align_fn`; cached per source.
    Failures are kept (with their reason) and tried again only with `retry_failed`."""
    final = aligned_path(cache, aligner, source)
    done = load_alignments(cache, aligner, source)
    partial = final.with_name(final.name.replace(".json", ".jsonl.partial"))
    identity = getattr(align_fn, "identity", None)
    if done is not None and done.get("identity") != identity:
        # Kept until the new ones are complete: an interrupted re-alignment loses nothing.
        log(f"realspeech: {source.name}: alignments by {done.get('identity')} are stale ({identity} now): aligning again")
        done = None
    wanted = {r["id"] for r in records}
    if done is not None and retry_failed and set(done["failed"]) & wanted:
        done = {**done, "failed": {k: v for k, v in done["failed"].items() if k not in wanted}}
    if done is not None and set(done["phones"]) | set(done["failed"]) >= wanted:
        log(f"realspeech: {source.name}: aligned with {aligner} already ({len(done['phones'])} utterances)")
        return done
    partial.parent.mkdir(parents=True, exist_ok=True)
    if partial.is_file() and not partial.with_name(partial.name + ".identity").is_file():
        partial.unlink()
    if partial.is_file() and partial.with_name(partial.name + ".identity").read_text() != str(identity):
        partial.unlink()  # begun by another aligner version
    write_text_atomic(partial.with_name(partial.name + ".identity"), str(identity))
    rows = {}
    if done is not None:  # aligned before for other languages or utterances: kept
        rows.update({i: {"id": i, "phones": p} for i, p in done["phones"].items()})
        rows.update({i: {"id": i, "error": e} for i, e in done["failed"].items()})
    rows.update(_read_partial(partial))
    if retry_failed:
        rows = {k: r for k, r in rows.items() if "error" not in r or k not in wanted}
    # Rewrite the partial file without a cut-off last line before appending to it.
    write_text_atomic(partial, "".join(json.dumps(r, ensure_ascii=False) + "\n" for r in rows.values()))
    folder = converted_dir(source, cache)
    todo = [r for r in records if r["id"] not in rows]
    if todo:
        log(f"realspeech: {source.name}: aligning {len(todo)} utterances with {aligner}")
    with partial.open("a", encoding="utf-8") as f:
        for k, r in enumerate(todo):
            audio, sr = sf.read(folder / f"{r['id']}.wav", dtype="float32")
            try:
                phones = [(round(float(s), 4), round(float(e), 4), str(p)) for s, e, p in
                          align_fn(audio, sr, r["text"], r["language"])]
                row = {"id": r["id"], "phones": phones}
            except Exception as exc:  # noqa: BLE001 - every failure is recorded with its reason
                row = {"id": r["id"], "error": f"{type(exc).__name__}: {exc}"[:300]}
            f.write(json.dumps(row, ensure_ascii=False) + "\n")
            f.flush()
            rows[r["id"]] = row
            if (k + 1) % 100 == 0:
                log(f"realspeech: {source.name}: {k + 1}/{len(todo)} aligned")
    result = {"aligner": aligner, "identity": identity, "source": source.name,
              "phones": {i: r["phones"] for i, r in sorted(rows.items()) if "phones" in r},
              "failed": {i: r["error"] for i, r in sorted(rows.items()) if "error" in r}}
    write_text_atomic(final, json.dumps(result, ensure_ascii=False))
    os.remove(partial)
    partial.with_name(partial.name + ".identity").unlink(missing_ok=True)
    log(f"realspeech: {source.name}: {len(result['phones'])} aligned with {aligner}, {len(result['failed'])} failed")
    return result


def align_sources(sources: list[Source], cache: Path, choice: str = "auto", languages: set[str] | None = None,
                  log=print, retry_failed: bool = False) -> dict[str, dict]:
    """Align every converted source's utterances in the languages an aligner exists for."""
    project = project_aligner_available()
    fns: dict[str, object] = {}
    results = {}
    skipped: dict[str, int] = {}
    for source in sources:
        records = require_records(source, cache)
        by_aligner: dict[str, list[dict]] = {}
        for r in records:
            if languages is not None and r["language"] not in languages:
                continue
            a = aligner_for(r["language"], choice, project)
            if a is None:
                skipped[r["language"]] = skipped.get(r["language"], 0) + 1
                continue
            by_aligner.setdefault(a, []).append(r)
        for a, recs in by_aligner.items():
            if a not in fns:
                fns[a] = _Pocketsphinx() if a == "pocketsphinx" else _Project()
            results[(source.name, a)] = align_source(source, cache, a, recs, fns[a], log, retry_failed)
    if skipped:
        log("realspeech: not aligned (no aligner for the language yet: the project aligner, facepolicy.aligner, "
            "is missing or --aligner pocketsphinx): " + ", ".join(f"{k} {v}" for k, v in sorted(skipped.items())))
    return results


if __name__ == "__main__":  # pragma: no cover
    print(english_words(sys.argv[1]))
