"""Does a model lip-sync continuous real speech, per language? The continuous mode of `facepolicy realvoice`.

Held-out speakers' utterances from a corpus in the facepolicy-corpus layout (data/corpus-real from
`facepolicy realspeech`; or the synthetic data/corpus-default, whose test split tells a model that
under-fits from one that meets a domain gap) go through the reference streaming loop, each followed
by TAIL_S of digital silence, as the word check (real_voice.py) runs its words. Per language
(espeak-ng voices grouped by their first subtag: en-us and en-gb are "en"), a fixed seeded sample
of utterances. The numbers are the word check's (lip_gap.py), against the corpus's own rule targets
on the aligned phones, plus:

- closures *inside speech*: /p b m/ with a spoken phone on both sides, not next to a pause (a stop's
  silent hold is often aligned as a pause, and a face that has not opened yet is closed there);
- the vowel opening as a share of the rule reference's (median vowel gap over the reference's).

Methods: the model, the loudness -> jawOpen heuristic and the static template (as the word check
has them), and the reference itself scored as a method: by construction it catches what the rules
close and its vowel ratio is 1. The static template is closed everywhere, so it "catches" every
closure too; its vowel ratio of 0 is what fails it.
"""
from __future__ import annotations

import sys
import zlib
from pathlib import Path

import numpy as np

from .conditions import CONDITIONS, SETTLE_S, RealVoiceError, condition_audio
from .lip_gap import is_bilabial, phone_frames, pooled, word_measures

DEFAULT_PER_LANGUAGE = 40
DEFAULT_MIN_SECONDS = 1.0  # the corpus keeps 0.25 s of silence at each end: at least half a second of speech
# Speakers the real corpus files under a language they do not speak (Fish Fillets' English lines).
NOT_THEIR_LANGUAGE = {"fillets-en-parrot": "speaks German", "fillets-en-elk": "speaks Russian",
                      "fillets-en-pink": "groans, no words"}
# Issue 13's floors on continuous real speech: (key, comparison, value).
BARS = (("caught_pct", ">=", 70.0), ("inside_caught_pct", ">=", 60.0), ("false_per_10s", "<=", 1.0),
        ("vowel_ratio", ">=", 0.85))


def language_of(voice_language: str) -> str:
    return voice_language.split("-")[0]  # as realspeech.build.base_language groups them


def meets(key: str, value) -> bool | None:
    """Whether `value` meets issue 13's bar on `key` (None: no bar, or no value)."""
    for k, op, bar in BARS:
        if k == key and value is not None:
            return value >= bar if op == ">=" else value <= bar
    return None


def open_corpus(corpus: str | Path, split: str):
    from ..datasets.base import SPLITS
    from ..datasets.corpus import CorpusDataset

    root = Path(corpus)
    if not (root / "manifest.json").is_file():
        raise RealVoiceError(f"{root}: no corpus here (no manifest.json); build one with `facepolicy realspeech` "
                             "or `facepolicy corpus`")
    if split not in SPLITS:
        raise RealVoiceError(f"unknown split {split!r}; choose from {', '.join(SPLITS)}")
    return CorpusDataset(root)


def sample_utterances(ds, split: str, languages: list[str] | None, per_language: int, seed: int,
                      min_seconds: float, exclude: dict[str, str], strict: bool = True) -> dict[str, list[str]]:
    """{language: ids}: per language, `per_language` utterances of `split` of at least `min_seconds`,
    drawn with a generator seeded by (seed, language) alone, so asking for other languages does not
    change a language's sample. strict: a language asked for with nothing to draw is an error (else
    it is left out)."""
    voices = {v: ds.voices[v] for v in ds.manifest["splits"][split] if v not in exclude}
    by_lang: dict[str, list[str]] = {}
    for sid, meta in ds.sequences.items():
        if meta["voice"] in voices and meta["seconds"] >= min_seconds:
            by_lang.setdefault(language_of(voices[meta["voice"]]["language"]), []).append(sid)
    wanted = sorted(by_lang) if languages is None else list(languages)
    out = {}
    for lang in wanted:
        ids = sorted(by_lang.get(lang, []))
        if not ids:
            if strict and languages is not None:
                held = sorted({language_of(v["language"]) for v in ds.voices.values()
                               if v["split"] == split and v["id"] not in exclude})
                raise RealVoiceError(f"{ds.root}: no {split} utterances in language {lang!r} of at least {min_seconds:g} s "
                                     f"(no held-out speakers of it, or all shorter); the {split} split has "
                                     f"{', '.join(held) or 'no languages'}")
            continue
        pick = np.random.default_rng([seed, zlib.crc32(lang.encode())]).permutation(len(ids))[:per_language]
        out[lang] = [ids[i] for i in sorted(pick)]
    if not out:
        raise RealVoiceError(f"{ds.root}: no {split} utterances of at least {min_seconds:g} s to check")
    return out


def inside_speech(phones, fps: float, n_frames: int) -> list[bool]:
    """Per /p b m/ (in word_measures' order): a spoken phone on both sides, none of them a pause."""
    timed = [p for p in phones if p[1] > p[0]]
    flags = []
    for i, (a, b, p) in enumerate(timed):
        if len(phone_frames(a, b, fps, n_frames)) and is_bilabial(p):
            flags.append(0 < i < len(timed) - 1 and bool(timed[i - 1][2]) and bool(timed[i + 1][2]))
    return flags


def utterance_measures(gap_mm: np.ndarray, ref_gap_mm: np.ndarray, phones, fps: float) -> dict:
    m = word_measures(gap_mm, ref_gap_mm, [p for p in phones if p[1] > p[0]], fps)
    m["inside"] = inside_speech(phones, fps, len(ref_gap_mm))
    return m


def pool(per: list[dict], rest: list[dict], rest_gap: list[np.ndarray], ref_vowel_gap_mm: float | None) -> dict:
    """pooled()'s numbers plus closures inside speech and the vowel ratio to the reference."""
    out = pooled(per, rest, rest_gap)
    inside = [c for w in per for c, i in zip(w["bilabials"], w["inside"]) if i]
    out["inside_bilabials"] = len(inside)
    out["inside_caught_pct"] = 100.0 * float(np.mean(inside)) if inside else None
    out["speech_s"] = float(sum(w["speech_s"] for w in per))
    v = out["vowel_gap_mm"]
    out["vowel_ratio"] = v / ref_vowel_gap_mm if v is not None and ref_vowel_gap_mm else None
    return out


def continuous_check(model: str | Path, corpus: str | Path, *, split: str = "test", languages: list[str] | None = None,
                     per_language: int = DEFAULT_PER_LANGUAGE, min_seconds: float = DEFAULT_MIN_SECONDS,
                     exclude: dict[str, str] | None = None, strict: bool = True, seed: int = 0,
                     ddim_steps: int | None = None, initial_noise_scale: float | None = None,
                     template: str | Path | None = None, threads: int = 1, baselines: bool = True,
                     progress: bool = False, runtime=None) -> dict:
    """Run the continuous check of one model on one corpus split; plain floats (JSON-ready).

    model: exported folder or checkpoint, as real_voice_check takes. runtime: (runtime, asset, kind)
    already opened by open_policy_on_head (to check several corpora without reopening it).
    exclude: {speaker: reason} left out (default NOT_THEIR_LANGUAGE). strict: see sample_utterances.
    Returns {"model", "kind", "corpus", "split", "seed", "ddim_steps", "initial_noise_scale",
    "min_seconds", "excluded", "languages": {lang: {"ids", "speakers", "seconds", "results":
    {method: numbers}}}, "all": {method: numbers}}. Methods "model", and with baselines
    "heuristic", "static", "reference". Numbers: pooled()'s (lip_gap.py; rest only for the
    first three) plus inside_bilabials, inside_caught_pct, speech_s, vowel_ratio.
    """
    from ..contract.stream import gaussian_noise, run_stream
    from ..contract.windows import frame_at
    from .scoring import Scorer
    from .sources import loop_of, open_policy_on_head

    exclude = NOT_THEIR_LANGUAGE if exclude is None else exclude
    ds = open_corpus(corpus, split)
    chosen = sample_utterances(ds, split, languages, per_language, seed, min_seconds, exclude, strict)
    rt, asset, kind = runtime or open_policy_on_head(model, template, threads)
    cfg = rt.contract
    if ds.sample_rate != cfg.sample_rate or ds.fps != cfg.fps:
        raise RealVoiceError(f"{model}: runs at {cfg.sample_rate} Hz / {cfg.fps:g} fps; {ds.root} is "
                             f"{ds.sample_rate} Hz / {ds.fps:g} fps")
    if ds.template.shape != asset.neutral.shape or not np.allclose(ds.template, asset.neutral, atol=1e-6):
        raise RealVoiceError(f"{ds.root}: its faces are on another head than {model}'s template")
    scorer = Scorer(asset, cfg.sample_rate, cfg.fps, baselines)
    methods = scorer.methods

    acc = {lang: {m: ([], [], []) for m in methods + ["reference"]} for lang in chosen}
    total, done = sum(len(v) for v in chosen.values()), 0
    for lang, ids in chosen.items():
        for sid in ids:
            seq = ds[sid]
            ref_gap = scorer.gap(seq.vertices)
            acc[lang]["reference"][0].append(utterance_measures(ref_gap, ref_gap, seq.phones, cfg.fps))
            audio = condition_audio(seq.audio, cfg.sample_rate, CONDITIONS["silence"], np.random.default_rng(0))
            res = run_stream(rt, audio, ddim_steps=ddim_steps, initial_noise_scale=initial_noise_scale,
                             noise=gaussian_noise(zlib.crc32(f"{seed}/{sid}".encode())))
            if not np.all(np.isfinite(res.frames)):
                raise RealVoiceError(f"{model}: non-finite vertices on {sid}")
            start = frame_at(cfg, len(seq.audio) / cfg.sample_rate + SETTLE_S)
            scorer.add(acc[lang], scorer.predictions(res.frames, audio), ref_gap, seq.phones, start, utterance_measures)
            done += 1
            if progress:
                print(f"\r{ds.root.name} {split}: {done}/{total} utterances ({lang})", end="", flush=True, file=sys.stderr)
    if progress:
        print(file=sys.stderr)

    def results(parts: list[dict]) -> dict:
        merged = {m: tuple(sum((list(p[m][k]) for p in parts), []) for k in range(3)) for m in parts[0]}
        ref = pool(*merged["reference"], None)
        out = {m: pool(*merged[m], ref["vowel_gap_mm"]) for m in methods}
        ref["vowel_ratio"] = 1.0 if ref["vowel_gap_mm"] else None
        return {**out, "reference": ref}

    by_lang = {}
    for lang, ids in chosen.items():
        speakers = sorted({ds.sequences[i]["voice"] for i in ids})
        by_lang[lang] = {"ids": ids, "speakers": speakers, "seconds": float(sum(ds.sequences[i]["seconds"] for i in ids)),
                         "results": results([acc[lang]])}
    return {"model": str(model), "kind": kind, "corpus": str(ds.root), "split": split, "seed": seed,
            "ddim_steps": ddim_steps or cfg.ddim_steps,
            "initial_noise_scale": cfg.initial_noise_scale if initial_noise_scale is None else initial_noise_scale,
            **loop_of(rt), "min_seconds": min_seconds, "per_language": per_language,
            "excluded": {k: v for k, v in exclude.items() if k in ds.voices},
            "languages": by_lang, "all": results(list(acc.values()))}
