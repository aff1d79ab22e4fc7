"""Generate the corpus: speak every planned utterance, animate it, write audio + weight tracks,
then the manifest. Everything is drawn from generators seeded by (seed, voice, utterance), so
the result does not depend on the number of workers or the order they finish in."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
from dataclasses import asdict
from fractions import Fraction
from pathlib import Path

import numpy as np
import soundfile as sf
from scipy.signal import resample_poly

from ..animation import SpeakerStyle, UpperFaceModel, animate
from ..files import replace_folder
from ..speech.base import EngineUnavailable, Speech, SynthesisError, Voice
from ..template import SHIPPED_TEMPLATE, Template, load_template
from .splits import assign_splits
from .text import aligner_vocabulary, utterance_texts
from .voices import voice_plan

FPS = 30.0
SAMPLE_RATE = 16000
FORMAT = "facepolicy-corpus"
VERSION = 1
CHUNK = 10  # utterances per task: fine-grained progress, one festival process per chunk
TARGET_RMS_DB = -24.0

_engines: dict[str, object] = {}
_template: Template | None = None
_upper: UpperFaceModel | None = None


def stable_int(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")


def engine_for(name: str):
    if name not in _engines:
        if name == "espeak":
            from ..speech.espeak import EspeakEngine as E
        elif name == "mbrola":
            from ..speech.mbrola import MbrolaEngine as E
        elif name == "flite":
            from ..speech.flite import FliteEngine as E
        elif name == "festival":
            from ..speech.festival import FestivalEngine as E
        elif name == "piper":
            from ..speech.piper import PiperEngine as E
        else:
            raise ValueError(f"unknown engine {name!r}")
        _engines[name] = E()
    return _engines[name]


def to_corpus_audio(speech: Speech, rng: np.random.Generator) -> np.ndarray:
    """Resample to 16 kHz and bring every voice to a common speech level (augmentation varies it)."""
    audio = speech.audio.astype(np.float64)
    if speech.sample_rate != SAMPLE_RATE:
        r = Fraction(SAMPLE_RATE, speech.sample_rate)
        audio = resample_poly(audio, r.numerator, r.denominator)
    return to_speech_level(audio, rng)


def to_speech_level(audio: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Active-sample RMS at TARGET_RMS_DB ± 3 dB (one draw from rng), peaks kept under 0.98; float32.
    Real recordings are brought to the same level (realspeech/convert.py)."""
    audio = np.asarray(audio, np.float64).copy()
    active = np.abs(audio) > 0.01 * np.max(np.abs(audio))
    rms = np.sqrt(np.mean(audio[active] ** 2)) if active.any() else 1.0
    audio *= 10 ** ((TARGET_RMS_DB + rng.uniform(-3, 3)) / 20) / max(rms, 1e-9)
    peak = np.max(np.abs(audio))
    if peak > 0.98:
        audio *= 0.98 / peak
    return audio.astype(np.float32)


def _init_worker(template_dir: str) -> None:
    global _template, _upper
    _engines.clear()  # engines are found again per run: an engine missing now must be reported now
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _template = load_template(template_dir)
    _upper = UpperFaceModel.from_capture(_template.capture_weights, _template.capture_fps, FPS)


def run_chunk(task: tuple[dict, list[tuple[int, str]], int, str]) -> dict:
    """Synthesize and animate one chunk of one voice's utterances into `out`."""
    voice_d, items, seed, out = task
    voice = Voice(**{**voice_d, "params": tuple(tuple(p) for p in voice_d["params"])})
    style = SpeakerStyle.sample(np.random.default_rng([seed, stable_int(voice.id), 1]))
    failed: dict[str, str] = {}
    try:
        engine = engine_for(voice.engine)
        texts = [t for _, t in items]
        speeches = None
        if hasattr(engine, "synthesize_many"):
            try:
                speeches = engine.synthesize_many(texts, voice)
            except SynthesisError:
                speeches = None  # one bad utterance spoils a batch: redo them one by one below
        if speeches is None:
            speeches = []
            for k, t in items:
                try:
                    speeches.append(engine.synthesize(t, voice))
                except SynthesisError as exc:  # reported in the manifest, never dropped silently
                    failed[f"{voice.id}/{k:04d}"] = str(exc)
                    speeches.append(None)
    except EngineUnavailable as exc:
        return {"voice": voice.id, "unavailable": str(exc), "records": [], "failed": {}}
    records = []
    for (k, text), speech in zip(items, speeches):
        if speech is None:
            continue
        rng = np.random.default_rng([seed, stable_int(voice.id), 2, k])
        audio = to_corpus_audio(speech, rng)
        weights, visemes = animate(speech.phones, audio, SAMPLE_RATE, FPS, style, _upper, rng)
        if not np.all(np.isfinite(weights)):
            raise FloatingPointError(f"{voice.id} utterance {k}: non-finite weights")
        seq_id = f"{voice.id}/{k:04d}"
        wav = Path(out) / "wav" / f"{seq_id}.wav"
        track = Path(out) / "tracks" / f"{seq_id}.npz"
        wav.parent.mkdir(parents=True, exist_ok=True)
        track.parent.mkdir(parents=True, exist_ok=True)
        sf.write(wav, audio, SAMPLE_RATE, subtype="PCM_16")
        phones = speech.phones
        np.savez(track, weights=weights.astype(np.float16), viseme_ids=visemes.astype(np.int8),
                 phone_start=np.array([p[0] for p in phones], np.float32),
                 phone_end=np.array([p[1] for p in phones], np.float32),
                 phone=np.array([p[2] for p in phones], dtype=str))
        records.append({"id": seq_id, "voice": voice.id, "text": text, "samples": int(len(audio)),
                        "frames": int(len(weights)), "seconds": round(len(audio) / SAMPLE_RATE, 3),
                        "phones": sorted({p[2] for p in phones if p[2]})})
    return {"voice": voice.id, "records": records, "style": style.to_dict(), "failed": failed}


def generate(out: str | Path, size: str, seed: int = 0, workers: int = 2, template_dir: str | Path | None = None,
             engines: set[str] | None = None, progress: bool = True, replace: bool = False) -> dict:
    """Write a corpus to `out`. It is built in a temporary folder and renamed at the end, so a
    reader never sees a half-written corpus; with `replace` an existing one is swapped out only
    then."""
    from tqdm import tqdm

    out = Path(out)
    if out.exists() and not replace:
        raise FileExistsError(f"{out} already exists; remove it or pass --force")
    template_dir = Path(template_dir) if template_dir else SHIPPED_TEMPLATE
    template = load_template(template_dir)  # fails early, with the command to create it
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    (tmp / "template").mkdir(parents=True)
    for name in ("template.glb", "regions.json", "regions.png", "NOTICE"):
        if (template_dir / name).exists():
            shutil.copy2(template_dir / name, tmp / "template" / name)

    plan = [(v, n) for v, n in voice_plan(size) if engines is None or v.engine in engines]
    tasks = []
    for voice, count in plan:
        # Voices timed by forced alignment may only say words the aligner's dictionary has.
        # (one sentence at a time: pocketsphinx failed on a third of two-sentence Piper utterances)
        aligned = voice.engine == "piper"
        texts = utterance_texts(voice.language, count, np.random.default_rng([seed, stable_int(voice.id), 0]),
                                aligner_vocabulary() if aligned else None, max_sentences=1 if aligned else 2)
        items = list(enumerate(texts))
        for i in range(0, len(items), CHUNK):
            tasks.append((asdict(voice), items[i:i + CHUNK], seed, str(tmp)))
    # Slow engines first, so that the last minutes are not one festival chunk on one core.
    order = {"piper": 0, "festival": 1, "flite": 2, "mbrola": 3, "espeak": 4}
    tasks.sort(key=lambda t: order.get(t[0]["engine"], 9))

    t0 = time.time()
    results = []
    bar = tqdm(total=sum(len(t[1]) for t in tasks), unit="utt", desc=f"corpus {size}", disable=not progress, file=sys.stderr)
    if workers > 1:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(workers, initializer=_init_worker, initargs=(str(template_dir),)) as pool:
            for res in pool.imap_unordered(run_chunk, tasks):
                results.append(res)
                bar.update(len(res["records"]) or CHUNK)
    else:
        _init_worker(str(template_dir))
        for task in tasks:
            res = run_chunk(task)
            results.append(res)
            bar.update(len(res["records"]) or len(task[1]))
    bar.close()

    unavailable = {}
    for r in results:
        if "unavailable" in r:
            unavailable[r["voice"]] = r["unavailable"]
    for vid, msg in sorted(unavailable.items()):
        print(f"facepolicy corpus: skipped voice {vid}: {msg}", file=sys.stderr)
    failed = {k: v for r in results for k, v in r.get("failed", {}).items()}
    for sid, msg in sorted(failed.items()):
        print(f"facepolicy corpus: utterance {sid} left out: {msg}", file=sys.stderr)
    voices = [v for v, _ in plan if v.id not in unavailable]
    if not voices:
        raise EngineUnavailable("no speech engine is available; run scripts/install-system.sh")
    splits, held = assign_splits(voices, seed)
    manifest = build_manifest(results, voices, splits, held, size, seed, workers, time.time() - t0, template, unavailable)
    manifest["failed"] = dict(sorted(failed.items()))
    (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1, ensure_ascii=False))
    replace_folder(tmp, out)
    return manifest


def build_manifest(results, voices, splits, held, size, seed, workers, seconds, template, unavailable) -> dict:
    by_voice: dict[str, list[dict]] = {}
    styles = {}
    for r in results:
        by_voice.setdefault(r["voice"], []).extend(r["records"])
        if "style" in r:
            styles[r["voice"]] = r["style"]
    sequences, voice_rows = {}, []
    totals = {"train": 0.0, "val": 0.0, "test": 0.0}
    languages: dict[str, float] = {}
    engines: dict[str, dict] = {}
    phones_by_language: dict[str, set] = {}
    for v in voices:
        recs = sorted(by_voice.get(v.id, []), key=lambda r: r["id"])
        secs = sum(r["seconds"] for r in recs)
        split = splits[v.id]
        totals[split] += secs
        languages[v.language] = languages.get(v.language, 0.0) + secs
        e = engines.setdefault(v.engine, {"voices": 0, "seconds": 0.0})
        e["voices"] += 1
        e["seconds"] += secs
        for r in recs:
            phones_by_language.setdefault(v.language, set()).update(r.pop("phones"))
            sequences[r["id"]] = {k: r[k] for k in ("voice", "frames", "samples", "seconds", "text")}
        voice_rows.append({"id": v.id, "engine": v.engine, "name": v.name, "language": v.language, "person": v.person,
                           "params": dict(v.params), "split": split, "utterances": len(recs),
                           "seconds": round(secs, 2), "style": styles.get(v.id)})
    return {
        "format": FORMAT, "version": VERSION, "size": size, "seed": seed,
        "fps": FPS, "sample_rate": SAMPLE_RATE,
        "template": {"dir": "template", "head_vertex_count": int(len(template.neutral)),
                     "morph_targets": template.morph_names},
        "weights": "tracks/<id>.npz: weights (T, 52) float16 ARKit weights in template order; vertices = "
                   "neutral + weights @ deltas. viseme_ids (T,) int8; phone_start/phone_end/phone (IPA, '' = silence)",
        "counts": {"sequences": len(sequences), "voices": len(voices),
                   "by_split": {s: sum(1 for v in voice_rows if v["split"] == s) for s in ("train", "val", "test")}},
        "durations": {"total_hours": round(sum(totals.values()) / 3600, 3),
                      "by_split_hours": {k: round(x / 3600, 3) for k, x in totals.items()}},
        "languages": {k: round(x, 1) for k, x in sorted(languages.items())},
        "phones_by_language": {k: sorted(x) for k, x in sorted(phones_by_language.items())},
        "engines": {k: {"voices": x["voices"], "seconds": round(x["seconds"], 1)} for k, x in sorted(engines.items())},
        "held_out_engine": held,
        "splits": {s: [v["id"] for v in voice_rows if v["split"] == s] for s in ("train", "val", "test")},
        "unavailable": unavailable,
        "generation": {"seconds": round(seconds, 1), "workers": workers},
        "voices": voice_rows,
        "sequences": sequences,
    }
