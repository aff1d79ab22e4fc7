"""Face targets for the aligned real utterances, written as a facepolicy corpus.

The same rules as the synthetic corpus (`corpus/generate.py` `run_chunk`): phones -> visemes ->
coarticulation -> loudness-driven jaw -> speaker style -> sealed bilabials -> upper face from the
template's capture clip, one `SpeakerStyle` drawn per speaker from the seed. The layout is the
synthetic corpus's (manifest.json, template/, wav/<speaker>/<key>.wav, tracks/<speaker>/<key>.npz),
so `CorpusDataset` and `facepolicy train --data` read it unchanged. Extra manifest keys:
`sources` (licence, attribution, packages, minutes), `held_out_languages`, `alignment` (which
aligner timed each language), `minutes` (per language, speaker and source).

Splits keep speakers (persons: Allison Smith speaks English and Spanish) whole; the held-out
languages are in test only (`assign_real_splits`)."""
from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import soundfile as sf

from ..corpus.generate import FORMAT, FPS, SAMPLE_RATE, VERSION, stable_int
from ..files import replace_folder
from .align import aligned_path, aligner_for, load_alignments, project_aligner_available
from .convert import converted_dir, require_records
from .sources import FESTVOX_RU_TO_IPA, SOURCES, Source, parse_festvox_lab

DEFAULT_HELD_OUT = ("it", "bg")
MIN_TEST_SPEAKER_S = 60.0
TEST_SHARE = 0.1


def base_language(language: str) -> str:
    return language.split("-")[0]


def assign_real_splits(speakers: dict[str, dict], held_out_languages: list[str] | tuple[str, ...],
                       share: float = TEST_SHARE, min_seconds: float = MIN_TEST_SPEAKER_S) -> dict[str, str]:
    """{speaker id: split} from {speaker id: {"language", "person", "seconds"}}.

    A person's speakers share a split (Allison Smith speaks English and Spanish). Languages are
    compared without their region ('en-us' and 'en-gb' are English). Every person of a held-out
    language is in test. In every other language the persons are taken smallest first into test
    until it holds `min_seconds` and `share` of the language, then into val likewise, as long as
    train keeps half of the language's speech and at least one person: so a language with one
    speaker stays in train, and test gets small speakers before large ones."""
    held = {base_language(x) for x in held_out_languages}
    person_split: dict[str, str] = {}
    for s in speakers.values():
        if base_language(s["language"]) in held:
            person_split[s["person"]] = "test"
    seconds: dict[str, dict[str, float]] = {}
    for s in speakers.values():
        per = seconds.setdefault(base_language(s["language"]), {})
        per[s["person"]] = per.get(s["person"], 0.0) + s["seconds"]
    for lang in sorted(seconds):  # a person of several languages is placed by the first of them
        if lang in held:
            continue
        per = seconds[lang]
        total = sum(per.values())
        free = sorted((sec, p) for p, sec in per.items() if p not in person_split)
        in_split = {"train": sum(sec for p, sec in per.items() if person_split.get(p) == "train"), "val": 0.0, "test": 0.0}
        for p, sec in per.items():
            if person_split.get(p) in ("val", "test"):
                in_split[person_split[p]] += sec
        for split in ("test", "val"):
            target = max(min_seconds, share * total)
            while free and in_split[split] < target:
                sec, p = free[0]
                left = sum(x for x, _ in free[1:]) + in_split["train"]
                if len(free) < 2 and in_split["train"] == 0 or left < 0.5 * total:
                    break
                free.pop(0)
                person_split[p] = split
                in_split[split] += sec
    return {sid: person_split.get(s["person"], "train") for sid, s in speakers.items()}


def notice_text(sources: list[Source] | list[str] | dict) -> str:
    """The NOTICE lines a model folder needs for the real speech it was trained on: each source's
    packages, licence and attribution. Accepts Source objects, source names, or a corpus manifest."""
    if isinstance(sources, dict):
        rows = [(n, s["packages"], s["licence"], s["attribution"], s.get("url", ""))
                for n, s in sorted(sources.get("sources", {}).items()) if s.get("utterances", 1) > 0]
    else:
        objs = [SOURCES[s] if isinstance(s, str) else s for s in sources]
        rows = [(s.name, [list(p) for p in s.packages], s.licence, s.attribution, s.url) for s in objs]
    lines = ["Real recorded speech used in training (corpus built by `facepolicy realspeech`;",
             "the recordings were decoded, resampled to 16 kHz mono, trimmed of silence at both ends and",
             "level-normalised; the face targets were derived from them by rule):", ""]
    for name, packages, licence, attribution, url in rows:
        pk = ", ".join(f"{p} {v}" for p, v in packages)
        lines += [f"- {name}: {attribution.rstrip('.')}.", f"  Debian packages: {pk}. Licence: {licence}." + (f" {url}" if url else ""), ""]
    return "\n".join(lines).rstrip() + "\n"


def inputs_fingerprint(sources, cache: Path, aligner: str, languages, held, seed: int, template_dir: Path) -> str:
    """A hash of everything a build reads: the sources' converted records and alignments, the
    settings, the template. Equal fingerprints: the corpus would come out the same."""
    import hashlib

    h = hashlib.sha256()
    h.update(json.dumps([aligner, sorted(languages) if languages else None, list(held), seed,
                         project_aligner_available()]).encode())
    for source in sources:
        files = [converted_dir(source, cache) / "records.json"] + [aligned_path(cache, a, source) for a in
                                                                    ("pocketsphinx", "project")]
        for f in files:
            h.update(f.as_posix().encode())
            if f.is_file():
                h.update(hashlib.sha256(f.read_bytes()).digest())
    for name in ("template.glb", "regions.json"):
        f = Path(template_dir) / name
        if f.is_file():
            h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def _phones_cover(phones, seconds: float):
    from ..speech.base import fill_gaps

    return fill_gaps([(float(s), float(e), str(p)) for s, e, p in phones], seconds)


def build(out: Path, sources: list[Source], cache: Path, aligner: str = "auto", languages: set[str] | None = None,
          held_out_languages: list[str] | None = None, seed: int = 0, template_dir: str | Path | None = None,
          replace: bool = False, log=print) -> dict:
    """Write the corpus of every converted and aligned utterance to `out` (built in
    `out.partial`, renamed when complete)."""
    from ..animation import SpeakerStyle, UpperFaceModel, animate
    from ..template import SHIPPED_TEMPLATE, load_template

    out = Path(out)
    held = list(held_out_languages or DEFAULT_HELD_OUT)
    template_dir = Path(template_dir) if template_dir else SHIPPED_TEMPLATE
    inputs = inputs_fingerprint(sources, cache, aligner, languages, held, seed, template_dir)
    if out.exists():
        try:
            existing = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            existing = {}
        if existing.get("inputs") == inputs:
            log(f"realspeech: {out} is up to date (same converted audio, alignments and settings)")
            return existing
        if not replace:
            raise FileExistsError(f"{out} already exists and was built from other inputs; remove it or pass --force")
    template = load_template(template_dir)
    upper = UpperFaceModel.from_capture(template.capture_weights, template.capture_fps, FPS)
    project = project_aligner_available()
    t0 = time.time()

    # Every utterance that has a converted wav and phones from the aligner its language uses.
    utts, failed, unaligned = [], {}, {}
    source_rows = {}
    alignment_of: dict[str, str] = {}
    for source in sources:
        records = require_records(source, cache)
        cache_align: dict[str, dict | None] = {}
        for r in records:
            if languages is not None and r["language"] not in languages:
                continue
            a = aligner_for(r["language"], aligner, project)
            if a is None:
                unaligned[r["language"]] = unaligned.get(r["language"], 0.0) + r["seconds"]
                continue
            if a not in cache_align:
                cache_align[a] = load_alignments(cache, a, source)
            al = cache_align[a]
            if al is None or (r["id"] not in al["phones"] and r["id"] not in al["failed"]):
                unaligned[r["language"]] = unaligned.get(r["language"], 0.0) + r["seconds"]
                continue
            if r["id"] in al["failed"]:
                failed[f"{source.name}/{r['id']}"] = al["failed"][r["id"]]
                continue
            alignment_of[r["language"]] = a
            utts.append((source, r, al["phones"][r["id"]]))
        source_rows[source.name] = {"packages": [list(p) for p in source.packages], "licence": source.licence,
                                    "attribution": source.attribution, "url": source.url,
                                    "utterances": 0, "seconds": 0.0}
    if not utts:
        raise FileNotFoundError("no aligned utterances to build from; run `facepolicy realspeech align` first "
                                f"(alignments in {cache / 'aligned'})")

    speakers: dict[str, dict] = {}
    for source, r, _ in utts:
        s = speakers.setdefault(r["speaker"], {"language": r["language"], "person": r["person"], "source": source.name,
                                               "seconds": 0.0})
        s["seconds"] += r["seconds"]
    splits = assign_real_splits(speakers, held)

    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    (tmp / "template").mkdir(parents=True)
    for name in ("template.glb", "regions.json", "regions.png", "NOTICE"):
        if (template_dir / name).exists():
            shutil.copy2(template_dir / name, tmp / "template" / name)
    styles = {sid: SpeakerStyle.sample(np.random.default_rng([seed, stable_int(sid), 1])) for sid in speakers}
    sequences, phones_by_language = {}, {}
    for k, (source, r, phones) in enumerate(utts):
        seq_id = f"{r['speaker']}/{r['id']}"
        src_wav = converted_dir(source, cache) / f"{r['id']}.wav"
        audio, sr = sf.read(src_wav, dtype="float32")
        if sr != SAMPLE_RATE:
            raise ValueError(f"{src_wav}: {sr} Hz, expected {SAMPLE_RATE}")
        seconds = len(audio) / SAMPLE_RATE
        phones = _phones_cover(phones, seconds)
        rng = np.random.default_rng([seed, stable_int(r["speaker"]), 2, stable_int(r["id"])])
        try:
            weights, visemes = animate(phones, audio, SAMPLE_RATE, FPS, styles[r["speaker"]], upper, rng)
        except ValueError as exc:  # a phone the animation rules do not know: listed, not dropped silently
            failed[f"{source.name}/{r['id']}"] = f"animation: {exc}"
            continue
        if not np.all(np.isfinite(weights)):
            raise FloatingPointError(f"{seq_id}: non-finite weights")
        wav = tmp / "wav" / f"{seq_id}.wav"
        track = tmp / "tracks" / f"{seq_id}.npz"
        wav.parent.mkdir(parents=True, exist_ok=True)
        track.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(src_wav, wav)  # the converted file as it is (same disk: no copy)
        except OSError:
            shutil.copyfile(src_wav, wav)
        extra = {}
        if "lab" in r:  # festvox-ru: the recording's own phone labels, for checking an aligner
            ref = parse_festvox_lab((converted_dir(source, cache) / r["lab"]).read_text())
            extra = {"ref_phone_start": np.array([p[0] for p in ref], np.float32),
                     "ref_phone_end": np.array([p[1] for p in ref], np.float32),
                     "ref_phone": np.array([FESTVOX_RU_TO_IPA.get(p[2], p[2]) for p in ref], dtype=str),
                     "ref_phone_label": np.array([p[2] for p in ref], dtype=str)}
            lab_dst = tmp / "labels" / f"{seq_id}.lab"
            lab_dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(converted_dir(source, cache) / r["lab"], lab_dst)
        np.savez(track, weights=weights.astype(np.float16), viseme_ids=visemes.astype(np.int8),
                 phone_start=np.array([p[0] for p in phones], np.float32),
                 phone_end=np.array([p[1] for p in phones], np.float32),
                 phone=np.array([p[2] for p in phones], dtype=str), **extra)
        sequences[seq_id] = {"voice": r["speaker"], "frames": int(len(weights)), "samples": int(len(audio)),
                             "seconds": round(seconds, 3), "text": r["text"], "source": source.name,
                             "original": r["original"], "aligner": alignment_of[r["language"]]}
        phones_by_language.setdefault(r["language"], set()).update(p for _, _, p in phones if p)
        source_rows[source.name]["utterances"] += 1
        source_rows[source.name]["seconds"] += seconds
        if (k + 1) % 1000 == 0:
            log(f"realspeech: built {k + 1}/{len(utts)}")

    manifest = _manifest(sequences, speakers, splits, styles, held, source_rows, phones_by_language, alignment_of,
                         failed, unaligned, template, seed, time.time() - t0)
    manifest["inputs"] = inputs
    (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1, ensure_ascii=False), encoding="utf-8")
    (tmp / "NOTICE").write_text(notice_text(manifest), encoding="utf-8")
    replace_folder(tmp, out)
    return manifest


def _manifest(sequences, speakers, splits, styles, held, source_rows, phones_by_language, alignment_of, failed,
              unaligned, template, seed, seconds) -> dict:
    by_voice: dict[str, list[float]] = {}
    for m in sequences.values():
        by_voice.setdefault(m["voice"], []).append(m["seconds"])
    voices = []
    totals = {"train": 0.0, "val": 0.0, "test": 0.0}
    languages: dict[str, float] = {}
    minutes_speaker, minutes_language, minutes_source = {}, {}, {}
    for sid in sorted(speakers):
        s = speakers[sid]
        secs = sum(by_voice.get(sid, []))
        totals[splits[sid]] += secs
        languages[s["language"]] = languages.get(s["language"], 0.0) + secs
        minutes_speaker[sid] = round(secs / 60, 2)
        voices.append({"id": sid, "engine": s["source"], "name": sid, "language": s["language"], "person": s["person"],
                       "params": {}, "split": splits[sid], "utterances": len(by_voice.get(sid, [])),
                       "seconds": round(secs, 2), "style": styles[sid].to_dict()})
    for lang, secs in languages.items():
        minutes_language[lang] = round(secs / 60, 2)
    for name, row in source_rows.items():
        row["seconds"] = round(row["seconds"], 1)
        minutes_source[name] = round(row["seconds"] / 60, 2)
    return {
        "format": FORMAT, "version": VERSION, "size": "real", "seed": seed, "fps": FPS, "sample_rate": SAMPLE_RATE,
        "kind": "real recorded speech (facepolicy realspeech); face targets by the corpus's rules from aligned phones",
        "template": {"dir": "template", "head_vertex_count": int(len(template.neutral)),
                     "morph_targets": template.morph_names},
        "weights": "tracks/<id>.npz: weights (T, 52) float16 ARKit weights in template order; vertices = "
                   "neutral + weights @ deltas. viseme_ids (T,) int8; phone_start/phone_end/phone (IPA, '' = silence) "
                   "from the aligner; festvox-ru tracks also carry ref_phone_* (the recording's own labels, IPA)",
        "audio": "wav/<id>.wav: 16 kHz mono float32, silence at both ends trimmed to 0.25 s (festvox-ru untrimmed), "
                 "speech level -24 dBFS RMS ± 3 dB",
        "counts": {"sequences": len(sequences), "voices": len(voices),
                   "by_split": {s: sum(1 for v in voices if v["split"] == s) for s in ("train", "val", "test")}},
        "durations": {"total_hours": round(sum(totals.values()) / 3600, 3),
                      "by_split_hours": {k: round(x / 3600, 3) for k, x in totals.items()}},
        "languages": {k: round(x, 1) for k, x in sorted(languages.items())},
        "phones_by_language": {k: sorted(x) for k, x in sorted(phones_by_language.items())},
        "engines": {n: {"voices": sum(1 for v in voices if v["engine"] == n), "seconds": r["seconds"]}
                    for n, r in sorted(source_rows.items())},
        "held_out_engine": None,
        "held_out_languages": list(held),
        "splits": {s: [v["id"] for v in voices if v["split"] == s] for s in ("train", "val", "test")},
        "alignment": dict(sorted(alignment_of.items())),
        "not_aligned_minutes": {k: round(v / 60, 2) for k, v in sorted(unaligned.items())},
        "minutes": {"by_language": dict(sorted(minutes_language.items())), "by_speaker": minutes_speaker,
                    "by_source": dict(sorted(minutes_source.items()))},
        "sources": dict(sorted(source_rows.items())),
        "unavailable": {},
        "failed": dict(sorted(failed.items())),
        "generation": {"seconds": round(seconds, 1), "workers": 1},
        "voices": voices,
        "sequences": sequences,
    }
