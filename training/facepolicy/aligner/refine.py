"""`facepolicy aligner refine`: Viterbi training on real speech.

Each pass aligns the real utterances (the Asterisk prompts in five languages, phones from
espeak-ng via realspeech.transcript_phones) with the current model, keeps the alignments that
fit best (by the mean log posterior of their path), fine-tunes on them mixed with the synthetic
corpus, and measures festvox-ru again. festvox-ru itself is never trained on, so its labels stay
an independent check."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from .align import DEFAULT_CHECKPOINT, REPO, Aligner, load_aligner
from .data import Utterance, read_corpus

LANGUAGES = ("en", "es", "fr", "it", "ru")


def real_utterances(log=print) -> list[tuple[str, np.ndarray, list[str]]]:
    """(id, 16 kHz audio, transcript phones with optional pauses) of every Asterisk prompt."""
    from ..realspeech.phones import transcript_phones
    from .realdata import asterisk

    out = []
    for lang in LANGUAGES:
        utts = asterisk(lang)
        n = 0
        for u in utts:
            try:
                phones = transcript_phones(u.text, u.language)
            except Exception as exc:  # a text espeak-ng cannot read is left out, and counted
                log(f"aligner refine: {u.id}: no phones ({exc})")
                continue
            if sum(1 for p in phones if p) >= 3:
                out.append((u.id, u.audio, phones))
                n += 1
        log(f"aligner refine: {n} {lang} prompts")
    return out


def align_all(aligner: Aligner, utts, keep: float = 0.8) -> tuple[list[Utterance], dict]:
    """Align every utterance; keep the `keep` fraction whose path fits best."""
    scored = []
    for uid, audio, phones in utts:
        lp = aligner.log_posteriors(audio, 16000)
        spans = aligner.align_indexed(audio, 16000, phones, log_post=lp)
        segs = [(s, e, p) for (s, e), p in zip(spans, phones) if e > s]
        # fit: mean log posterior of the aligned class on each frame (silence outside the phones)
        from .data import IGNORE, frame_labels

        labels = frame_labels(segs, len(lp))
        ok = labels != IGNORE
        fit = float(lp[np.arange(len(lp))[ok], labels[ok]].mean()) if ok.any() else -99.0
        scored.append((fit, Utterance(uid, audio.astype(np.float32), segs)))
    scored.sort(key=lambda x: -x[0])
    kept = [u for _, u in scored[: max(1, int(len(scored) * keep))]]
    fits = np.array([f for f, _ in scored])
    return kept, {"aligned": len(scored), "kept": len(kept), "fit_median": round(float(np.median(fits)), 3)}


def festvox_error(checkpoint: Path) -> dict:
    from .check import evaluate, festvox_items, summary

    aligner = load_aligner(checkpoint)
    _, test = festvox_items(None)
    return summary(evaluate(aligner, test))


def run_refine(args: argparse.Namespace, log=print) -> int:
    from .train import TrainConfig, train

    torch.set_num_threads(args.threads)
    init = Path(args.init) if args.init else DEFAULT_CHECKPOINT
    out = Path(args.out)
    if not out.is_absolute():
        out = REPO / out
    synthetic = read_corpus(REPO / args.data if not Path(args.data).is_absolute() else args.data, "train")
    real = real_utterances(log)
    report = {"init": str(init), "passes": [], "festvox_ru_before": festvox_error(init)}
    log(f"aligner refine: festvox-ru before: {report['festvox_ru_before']}")
    current = init
    base = torch.load(init, map_location="cpu", weights_only=True)
    for k in range(1, args.passes + 1):
        t0 = time.time()
        aligner = load_aligner(current)
        kept, stats = align_all(aligner, real)
        # Sampling weights: real_fraction of the draws from the real utterances, the rest synthetic.
        n_syn, n_real = len(synthetic), len(kept)
        weights = np.concatenate([np.full(n_syn, (1 - args.real_fraction) / n_syn), np.full(n_real, args.real_fraction / n_real)])
        step_out = out.with_name(f"{out.stem}-pass{k}.pt")
        if step_out.exists():
            step_out.unlink()
        config = TrainConfig(out=str(step_out), minutes=args.minutes, lr=5e-4, warmup=20, threads=args.threads,
                             seed=100 + k, model=base["model_config"], val_utterances=0)
        train(config, synthetic + kept, [], init=str(current), weights=weights, log=log)
        ck = torch.load(step_out, map_location="cpu", weights_only=True)
        if "align_settings" in base:
            ck["align_settings"] = base["align_settings"]
        ck["refined"] = {"pass": k, "real_utterances": n_real, "real_fraction": args.real_fraction, "from": str(current)}
        torch.save(ck, step_out)
        err = festvox_error(step_out)
        row = {"pass": k, **stats, "minutes": round((time.time() - t0) / 60, 1), "festvox_ru": err}
        report["passes"].append(row)
        log(f"aligner refine: {json.dumps(row)}")
        current = step_out
    best = min([("init", report["festvox_ru_before"]["mean_ms"])] +
               [(f"pass{r['pass']}", r["festvox_ru"]["mean_ms"]) for r in report["passes"]], key=lambda x: x[1])
    report["best"] = best[0]
    torch.save(torch.load(current, map_location="cpu", weights_only=True), out)
    (out.with_suffix(".json")).write_text(json.dumps(report, indent=1))
    log(f"aligner refine: last pass -> {out}; lowest festvox-ru mean error: {best[0]} ({best[1]} ms)")
    return 0
