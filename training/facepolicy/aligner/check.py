"""`facepolicy aligner check`: phone-boundary error of the aligner, given the right phone sequence,
against three references:

- festvox-ru: the Russian voice's shipped phone labels (real speech, one male speaker);
  utterances ru_0001-ru_0100 are the dev part (the only data the alignment settings were
  chosen on), the rest the reported test part;
- English: pocketsphinx's forced alignment (speech/align.py) of the Asterisk English prompts
  (real speech, one female speaker), as agreement between two aligners;
- synthetic: the corpus test split's exact timings (voices and an engine never trained on).

A boundary is the end of every segment but the last (pauses included); its error is the
distance between the reference's and the aligner's boundary. Writes data/aligner/check.json."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from .align import REPO, Aligner, load_aligner

DEV_FESTVOX = 100  # ru_0001..ru_0100


def boundary_errors(reference: list[tuple[float, float, str]], spans: list[tuple[float, float]]) -> np.ndarray:
    """Absolute error (s) of every internal boundary: reference segment i's end against the
    aligner's end of the same entry."""
    ref = np.array([e for _, e, _ in reference[:-1]])
    got = np.array([e for _, e in spans[:-1]])
    return np.abs(ref - got)


def summary(errors: np.ndarray) -> dict:
    e = np.asarray(errors) * 1000
    if e.size == 0:
        return {"boundaries": 0}
    return {"boundaries": int(e.size), "mean_ms": round(float(e.mean()), 1), "median_ms": round(float(np.median(e)), 1),
            "within_20ms": round(float((e <= 20).mean()), 3), "within_50ms": round(float((e <= 50).mean()), 3)}


def clean(phones: list[tuple[float, float, str]]) -> list[tuple[float, float, str]]:
    """Zero-length segments dropped, neighbouring pauses merged."""
    out: list[tuple[float, float, str]] = []
    for s, e, p in phones:
        if e <= s:
            continue
        if out and p == "" and out[-1][2] == "":
            out[-1] = (out[-1][0], e, "")
        else:
            out.append((s, e, p))
    return out


def evaluate(aligner: Aligner, items: list[tuple[np.ndarray, list[tuple[float, float, str]]]],
             posteriors: list[np.ndarray] | None = None) -> np.ndarray:
    errors = []
    for k, (audio, ref) in enumerate(items):
        lp = posteriors[k] if posteriors is not None else None
        spans = aligner.align_indexed(audio, 16000, [p for _, _, p in ref], log_post=lp)
        errors.append(boundary_errors(ref, spans))
    return np.concatenate(errors) if errors else np.zeros(0)


def festvox_items(limit: int | None):
    from .realdata import festvox_ru

    utts = festvox_ru()
    items = [(u.audio, clean(u.reference)) for u in utts]
    dev, test = items[:DEV_FESTVOX], items[DEV_FESTVOX:]
    return dev, (test[:limit] if limit else test)


def english_items(limit: int | None, log=print):
    """Asterisk English prompts with pocketsphinx's phone alignment as the reference."""
    from ..speech.align import Aligner as Pocketsphinx
    from ..speech.base import SynthesisError
    from .realdata import asterisk

    ps = Pocketsphinx()
    items, skipped = [], 0
    for u in asterisk("en", min_words=3):
        if not ps.known_words(u.text):
            skipped += 1
            continue
        try:
            ref = clean(ps.align(u.audio, 16000, u.text))
        except SynthesisError:
            skipped += 1
            continue
        items.append((u.audio, ref))
        if limit and len(items) >= limit:
            break
    log(f"aligner check: {len(items)} English prompts aligned by pocketsphinx ({skipped} left out: words outside its dictionary or no alignment)")
    return items


def synthetic_items(data: str, limit: int | None):
    from .data import read_corpus

    utts = read_corpus(data, "test")
    step = max(1, len(utts) // limit) if limit else 1
    return [(u.samples(), clean(u.phones)) for u in utts[::step][:limit]]


def tune(aligner: Aligner, dev: list, log=print) -> dict:
    """Prior scale and minimum phone duration by the mean boundary error on festvox-ru's dev
    utterances, then the stop-onset correction tried at the best of them (posteriors computed once)."""
    post = [aligner.log_posteriors(a, 16000) for a, _ in dev]
    rows = []

    def trial(prior_scale: float, min_frames: int, stop_onsets: bool) -> dict:
        aligner.prior_scale, aligner.min_frames, aligner.stop_onsets = prior_scale, min_frames, stop_onsets
        row = {"prior_scale": prior_scale, "min_frames": min_frames, "stop_onsets": stop_onsets,
               **summary(evaluate(aligner, dev, post))}
        rows.append(row)
        return row

    for prior_scale in (0.4, 0.8, 1.2):
        for min_frames in (2, 3, 4, 5):
            trial(prior_scale, min_frames, False)
    best = min(rows, key=lambda r: r["mean_ms"])
    with_stops = trial(best["prior_scale"], best["min_frames"], True)
    if with_stops["mean_ms"] < best["mean_ms"]:
        best = with_stops
    chosen = {k: best[k] for k in ("prior_scale", "min_frames", "stop_onsets")}
    aligner.prior_scale, aligner.min_frames, aligner.stop_onsets = chosen["prior_scale"], chosen["min_frames"], chosen["stop_onsets"]
    log(f"aligner check: settings chosen on festvox-ru dev: {chosen} ({best['mean_ms']} ms mean)")
    return {"chosen": chosen, "grid": rows}


def run_check(args: argparse.Namespace, log=print) -> int:
    torch.set_num_threads(args.threads)
    path = Path(args.checkpoint) if args.checkpoint else None
    overrides = {k: v for k, v in (("min_frames", getattr(args, "min_frames", None)),
                                   ("prior_scale", getattr(args, "prior_scale", None))) if v is not None}
    aligner = load_aligner(path, **overrides)
    only = set(args.only or ["festvox-ru", "english", "synthetic"])
    result: dict = {"checkpoint": str(path or "default"), "checks": {}}
    t0 = time.time()
    if "festvox-ru" in only:
        dev, test = festvox_items(args.limit)
        if getattr(args, "tune", True):
            result["tuning"] = tune(aligner, dev, log)
        result["checks"]["festvox-ru"] = {"utterances": len(test), **summary(evaluate(aligner, test))}
    result["settings"] = {"prior_scale": aligner.prior_scale, "min_frames": aligner.min_frames, "stop_onsets": aligner.stop_onsets}
    if getattr(args, "save_settings", False):
        from .align import DEFAULT_CHECKPOINT, REFINED_CHECKPOINT

        ck_path = path or (REFINED_CHECKPOINT if REFINED_CHECKPOINT.is_file() else DEFAULT_CHECKPOINT)
        ck = torch.load(ck_path, map_location="cpu", weights_only=True)
        ck["align_settings"] = result["settings"]
        torch.save(ck, ck_path)
        log(f"aligner check: stored {result['settings']} in {ck_path}")
    if "english" in only:
        items = english_items(args.limit or 150, log)
        result["checks"]["english-vs-pocketsphinx"] = {"utterances": len(items), **summary(evaluate(aligner, items))}
    if "synthetic" in only:
        items = synthetic_items(args.data, args.limit or 200)
        result["checks"]["synthetic-test"] = {"utterances": len(items), **summary(evaluate(aligner, items))}
    result["seconds"] = round(time.time() - t0, 1)
    log(f"{'reference':26s} {'utts':>5s} {'bounds':>7s} {'mean ms':>8s} {'median':>7s} {'<=20ms':>7s} {'<=50ms':>7s}")
    for name, r in result["checks"].items():
        log(f"{name:26s} {r['utterances']:5d} {r['boundaries']:7d} {r.get('mean_ms', 0):8.1f} {r.get('median_ms', 0):7.1f} "
            f"{r.get('within_20ms', 0):7.1%} {r.get('within_50ms', 0):7.1%}")
    out = Path(args.json)
    if not out.is_absolute():
        out = REPO / out
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1, ensure_ascii=False))
    log(f"aligner check: wrote {out}")
    return 0
