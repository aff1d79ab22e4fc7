"""Does a model lip-sync *real* human voices? The check behind `facepolicy realvoice`.

The model only ever heard synthetic voices. This runs it, through the reference streaming loop
(closed loop, exactly as the browser does), on real recorded English words (Debian's
ktuberling-data, datasets/realwords.py) under several listening conditions, and measures what a
viewer sees on the midline lip gap (metrics.py's inner-lip vertex pair):

1. /p b m/ closures: a bilabial is *caught* when the gap falls to within CLOSED_MM of the
   neutral face's gap somewhere in the phone +- WINDOW_FRAMES frames (67 ms). *False closures*:
   runs of closed frames during speech that touch neither a bilabial's window nor a pause, per
   10 s of speech (a closure lasts at least one 33 ms frame, so the >= 30 ms rule holds by
   construction at 30 fps).
2. Vowel opening: median gap (above the neutral gap) over vowel frames, over bilabial frames,
   and the Pearson r of the gap track with the reference's (the corpus's animation rules applied
   to the real phone timings: a timing reference, not captured motion).
3. Rest: every word is followed by TAIL_S of digital silence or of the condition's noise; from
   SETTLE_S into that tail, the lips' distance from the neutral template (largest over lip
   vertices, per frame: median and max) and their per-frame motion (p95).
4. A laptop-microphone-like chain (48 kHz capture, 100 Hz - 7 kHz band, -12 dB, noise at 25 dB
   SNR, back to 16 kHz): closures, opening and rest again.
5. Why the face moves in silence: in the silent tails, the model's own per-frame displacement
   against the leak's pull back to the template (`silence_dynamics`).

The conditions are in conditions.py, the measures in lip_gap.py. Every method gets the same
numbers: the model, the loudness -> jawOpen heuristic (the corpus fit from `facepolicy eval`,
fixed here so no corpus is needed) and the static template. All noise (the conditions' and the
diffusion's) is seeded: a run is reproducible.

Call it from Python to compare models or checkpoints:

    from facepolicy.evaluate.real_voice import real_voice_check
    a = real_voice_check("models/default")                    # exported folder: ONNX graphs
    b = real_voice_check("runs/x/last.pt", baselines=False)   # checkpoint: PyTorch, EMA weights
    a["results"]["model"]["silence"]["caught_pct"], b["results"]["model"]["laptop mic"]["rest_offset_p50_mm"]

With --corpus (`facepolicy realvoice --model M --corpus data/corpus-real`) it checks continuous
speech instead: held-out speakers' utterances per language, in continuous.py.

Two models checked with the same seed hear exactly the same audio and (for the same horizon and
head) the same diffusion noise, so their numbers compare directly. The full check is 72 words x
6 conditions; on one core the ONNX model alone takes a few minutes, a checkpoint (PyTorch) about
twice as long. See `real_voice_check` for the arguments and every key of the returned dict.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

from ..contract.stream import MODEL_CLOSURE, add_sampling_arguments
from .conditions import CONDITIONS, SETTLE_S, RealVoiceError, condition_audio
from .lip_gap import CLOSED_MM, is_bilabial, pooled, silence_dynamics, word_measures
from .sources import add_loop_arguments, add_source_arguments, articulation_choice, closure_choice, loop_of, open_policy_on_head


FIGURE_WORDS = ("pizzeria_pepperoni", "umbrella", "pizzeria_salami")  # mid-word p, m b, m
FIGURE_CONDITIONS = ("silence", "laptop mic")

METHODS = {"model": "3DFacePolicy", "heuristic": "loudness → jawOpen", "static": "static template",
           "reference": "reference (rules on the real timings)"}


def real_voice_check(model: str | Path, *, words: str | Path | None = None, template: str | Path | None = None,
                     ddim_steps: int | None = None, seed: int = 0, limit: int | None = None,
                     only: list[str] | None = None, threads: int = 1, conditions: list[str] | None = None,
                     baselines: bool = True, initial_noise_scale: float | None = None,
                     figure: str | Path | None = None, progress: bool = False, closure=MODEL_CLOSURE,
                     articulation_gain: float | None = None) -> dict:
    """Run the real-voice check on one model; returns plain floats (JSON-ready).

    model: an exported model folder (models/default layout: its ONNX graphs run on onnxruntime)
        or a training checkpoint file (runs/x/last.pt: the PyTorch model, EMA weights). Both go
        through the same reference streaming loop the browser runs.
    words: folder of real recordings (default Debian's /usr/share/ktuberling/sounds/en).
    template: the head's folder, only needed for a checkpoint not trained on the shipped head.
    ddim_steps: DDIM steps (default the model's). seed: diffusion and condition noise (reproducible).
    limit: the first N words only (a quick look; the full set is 72 words, 37 /p b m/).
    only: these word ids only (file stems, e.g. ["pizzeria_pepperoni", "moon_hotel"]).
    conditions: names from CONDITIONS (default all). baselines: also the loudness -> jawOpen
        heuristic, the static template and the reference itself (the model alone when False).
    initial_noise_scale: standard deviation of the diffusion's starting sample (default: the model's own,
        the manifest's `scheduler.initial_noise_scale`, what the browser runs).
    figure: write a PNG of the lip-gap tracks of FIGURE_WORDS under FIGURE_CONDITIONS (those
        that are among the words and conditions run) against the reference and the heuristic.

    Returns {"model", "kind" ('onnx' | 'checkpoint'), "ddim_steps", "seed", "initial_noise_scale", "words",
    "conditions", "closure_threshold_mm", "results": {method: {condition: numbers}},
    "silence_dynamics"}. Methods: "model", and with baselines "heuristic", "static" and
    "reference" (labels in METHODS; the reference is the clean recording's timing target, under
    the one condition "clean", without rest numbers). Numbers per method and condition (mm: lip
    gap above the neutral face's gap unless said otherwise; None where undefined, e.g. no
    bilabial among the words):
      bilabials, caught_pct (% of /p b m/ closed within +-2 frames); medial_bilabials,
      medial_caught_pct (those after a spoken phone, where the lips must close from open; a
      word-initial one is closed from rest by any face that has not opened yet); false_per_10s
      (closures away from p b m and pauses, per 10 s of speech); bilabial_min_gap_mm (median over
      p b m of the smallest gap in the window; medial_min_gap_mm: the same over the mid-word
      ones); bilabial_gap_mm, vowel_gap_mm (median gap over
      those frames); gap_r (mean per-word Pearson r of the gap with the reference's);
      rest_offset_p50_mm, rest_offset_max_mm (the lips' largest vertex distance from the neutral
      template, from 0.5 s into the 3 s tail); rest_motion_p95_mm (per-frame lip motion there);
      rest_gap_p50_mm (the gap there).
    silence_dynamics (the model in the 'silence' condition, when it is run; same tail frames):
      push_p50_mm / push_p95_mm (the model's per-frame displacement G(a^n) on the lips), pull_p50_mm (the
      leak's lambda (x^n - template)), persistent_push_mm (per word, the tail's mean push:
      median over words), changing_push_p50_mm (the push minus that mean), hold_offset_mm (the
      offset a constant push of that mean holds against the leak: mean / lambda, median),
      motion_step_start_p50_mm / motion_within_step_p50_mm (per-frame lip motion on the first
      frame of a policy step, where a fresh diffusion sample takes over, and on the other seven).
    """
    from ..datasets.realwords import DEFAULT_ROOT, RealWordsDataset
    from ..contract.stream import gaussian_noise, run_stream
    from ..contract.windows import frame_at
    from .scoring import Scorer

    names = list(CONDITIONS) if conditions is None else list(conditions)
    unknown = [c for c in names if c not in CONDITIONS]
    if unknown or not names:
        raise RealVoiceError(f"unknown conditions {unknown}; choose from {', '.join(CONDITIONS)}")
    runtime, asset, kind = open_policy_on_head(model, template, threads, closure, articulation_gain)
    cfg = runtime.contract
    ds = RealWordsDataset(words or DEFAULT_ROOT, template_dir=asset.path)
    if ds.sample_rate != cfg.sample_rate or ds.fps != cfg.fps:
        raise RealVoiceError(f"{model}: runs at {cfg.sample_rate} Hz / {cfg.fps} fps; the real-word set is "
                             f"{ds.sample_rate} Hz / {ds.fps} fps")
    ids = all_ids = ds.ids("test")
    if only is not None:
        missing = [w for w in only if w not in ids]
        if missing:
            raise RealVoiceError(f"{ds.root}: no recordings named {missing}; the words are {', '.join(ids)}")
        ids = list(only)
    ids = ids[:limit] if limit else ids
    if not ids:
        raise RealVoiceError(f"{ds.root}: no words selected (only={only!r}, limit={limit!r})")
    scorer = Scorer(asset, cfg.sample_rate, cfg.fps, baselines)
    methods, gap_of = scorer.methods, scorer.gap

    acc = {m: {c: ([], [], []) for c in names} for m in methods}  # per word, rest, rest gap
    ref_words, dyn, tracks = [], [], {}
    # pocketsphinx's alignment of a word shifts by a frame or so with what the decoder aligned
    # before it, so every word is aligned in the full set's order: a subset run then sees the
    # same phones as the full run.
    wanted = set(ids)
    seqs = {}
    for sid in all_ids[: max(all_ids.index(i) for i in ids) + 1]:
        seq = ds[sid]
        if sid in wanted:
            seqs[sid] = seq
    for wi, sid in enumerate(ids):
        seq = seqs[sid]
        ref_gap = gap_of(seq.vertices)
        if baselines:
            ref_words.append(word_measures(ref_gap, ref_gap, seq.phones, cfg.fps))
        start = frame_at(cfg, len(seq.audio) / cfg.sample_rate + SETTLE_S)
        # Seeds from a word's and a condition's place in the full lists: a subset run (only=,
        # conditions=) draws the same noise for them as the full run.
        w = all_ids.index(sid)
        for cname in names:
            c = list(CONDITIONS).index(cname)
            audio = condition_audio(seq.audio, cfg.sample_rate, CONDITIONS[cname], np.random.default_rng([seed, c, w]))
            record = cname == "silence"
            res = run_stream(runtime, audio, ddim_steps=ddim_steps, noise=gaussian_noise(seed * 1000 + w),
                             record=record, initial_noise_scale=initial_noise_scale)
            if not np.all(np.isfinite(res.frames)):
                raise RealVoiceError(f"{model}: non-finite vertices on {sid} ({cname})")
            preds = scorer.predictions(res.frames, audio)
            if figure and sid in FIGURE_WORDS and cname in FIGURE_CONDITIONS:
                tracks[(sid, cname)] = {"reference": ref_gap, **{m: gap_of(f) for m, f in preds.items() if m != "static"}}
            scorer.add({m: acc[m][cname] for m in methods}, preds, ref_gap, seq.phones, start, word_measures)
            if record:
                dyn.append(silence_dynamics(res.steps, res.frames, scorer.template, asset.lip, cfg, start))
        if progress:
            print(f"\r{wi + 1}/{len(ids)} words", end="", flush=True)
    if progress:
        print()
    results = {m: {c: pooled(*acc[m][c]) for c in names} for m in methods}
    if figure:
        gap_figure(Path(figure), tracks, {sid: seqs[sid].phones for sid in seqs}, cfg.fps)
    if baselines:
        results["reference"] = {"clean": pooled(ref_words, [], [])}
    out = {"model": str(model), "kind": kind, "ddim_steps": ddim_steps or cfg.ddim_steps, "seed": seed,
           "initial_noise_scale": cfg.initial_noise_scale if initial_noise_scale is None else initial_noise_scale,
           **loop_of(runtime),
           "words": len(ids),
           "conditions": names, "closure_threshold_mm": CLOSED_MM, "results": results}
    if dyn:
        cat = lambda k: np.concatenate([d[k] for d in dyn])
        out["silence_dynamics"] = {
            "push_p50_mm": float(np.median(cat("push"))), "push_p95_mm": float(np.percentile(cat("push"), 95)),
            "pull_p50_mm": float(np.median(cat("pull"))),
            "persistent_push_mm": float(np.median([d["persistent_push_mm"] for d in dyn])),
            "changing_push_p50_mm": float(np.median(cat("changing_push"))),
            "motion_step_start_p50_mm": float(np.median(cat("motion_step_start"))),
            "motion_within_step_p50_mm": float(np.median(cat("motion_within_step"))),
            "hold_offset_mm": float(np.median([d["hold_offset_mm"] for d in dyn]))}
    return out


def gap_figure(path: Path, tracks: dict, phones: dict, fps: float) -> None:
    """Lip gap over time, one panel per (word, condition): the reference, the model and the
    heuristic, with the p b m phones shaded and the closure threshold drawn."""
    if not tracks:
        raise RealVoiceError(f"{path}: nothing to draw; the figure needs one of {FIGURE_WORDS} and one of "
                             f"{FIGURE_CONDITIONS} among the words and conditions run")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    words = [w for w in FIGURE_WORDS if any(k[0] == w for k in tracks)]
    conds = [c for c in FIGURE_CONDITIONS if any(k[1] == c for k in tracks)]
    fig, axes = plt.subplots(len(words), len(conds), figsize=(5.2 * len(conds), 2.3 * len(words)),
                             squeeze=False, sharey=True)
    style = {"reference": ("reference (rules on the real timings)", "black", "-"),
             "model": ("3DFacePolicy", "tab:blue", "-"), "heuristic": ("loudness → jawOpen", "0.5", "--")}
    for i, w in enumerate(words):
        for j, c in enumerate(conds):
            ax = axes[i][j]
            t = tracks.get((w, c))
            if t is None:
                ax.axis("off")
                continue
            end = len(t["reference"]) / fps + 1.0  # the word and the first second of its tail
            for a, b, p in phones[w]:
                if is_bilabial(p):
                    ax.axvspan(a, b, color="tab:red", alpha=0.15, lw=0)
            for m, (label, colour, ls) in style.items():
                if m in t:
                    g = t[m][: int(end * fps)]
                    ax.plot(np.arange(len(g)) / fps, g, color=colour, ls=ls, lw=1.3, label=label)
            ax.axhline(CLOSED_MM, color="tab:red", lw=0.8, ls=":")
            ax.set_xlim(0, end)
            ax.set_title(f"{w.split('_')[-1]}, {c}", fontsize=9)
            if j == 0:
                ax.set_ylabel("lip gap (mm)")
            if i == len(words) - 1:
                ax.set_xlabel("time (s)")
    axes[0][0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + f".tmp{os.getpid()}.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------------------
# CLI: facepolicy realvoice


def fmt(value, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def markdown(result: dict) -> str:
    header = ("| method | condition | p b m caught: all / mid-word | mid-word min gap (mm) | false closures / 10 s "
              "| vowel gap (mm) | gap r | rest offset p50 / max (mm) | rest motion p95 (mm) |")
    lines = [header, "|---" * 9 + "|"]
    for m, by_cond in result["results"].items():
        for c, r in by_cond.items():
            rest = f"{fmt(r.get('rest_offset_p50_mm'), '.2f')} / {fmt(r.get('rest_offset_max_mm'), '.2f')}"
            lines.append(f"| {METHODS[m]} | {c} | {fmt(r['caught_pct'], '.0f')} % / {fmt(r['medial_caught_pct'], '.0f')} % "
                         f"| {fmt(r['medial_min_gap_mm'], '.2f')} | {fmt(r['false_per_10s'], '.1f')} "
                         f"| {fmt(r['vowel_gap_mm'], '.2f')} | {fmt(r['gap_r'], '.2f')} "
                         f"| {rest} | {fmt(r.get('rest_motion_p95_mm'), '.2f')} |")
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_source_arguments(p)
    add_sampling_arguments(p)
    add_loop_arguments(p)
    p.add_argument("--words", default=None, help="folder of real recorded words (default: ktuberling-data's English words)")
    p.add_argument("--template", default=None, help="template folder, for a checkpoint trained on another head")
    p.add_argument("--conditions", nargs="+", default=None, metavar="NAME",
                   help=f"subset of the conditions (default all: {'; '.join(CONDITIONS)})")
    p.add_argument("--limit", type=int, default=None, help="only the first N words")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no-baselines", action="store_true")
    p.add_argument("--json", default=None, help="write all numbers to this JSON file")
    p.add_argument("--figure", default=None, help="write a PNG of the lip-gap tracks of a few words")
    from .continuous_cli import add_arguments as add_continuous_arguments

    add_continuous_arguments(p)


def run(args) -> int:
    from ..contract.manifest import ManifestError
    from ..datasets.base import DatasetError
    from ..files import write_json_atomic
    from ..model.checkpoint import CheckpointError
    from ..cores import passive_omp_wait

    passive_omp_wait()

    if args.checkpoint and not Path(args.checkpoint).is_file():
        raise SystemExit(f"realvoice: {args.checkpoint}: no such checkpoint file")
    if args.model and not Path(args.model).is_dir():
        raise SystemExit(f"realvoice: {args.model}: no such model folder")
    if args.corpus:
        from .continuous_cli import run as run_continuous

        return run_continuous(args)
    try:
        result = real_voice_check(args.model or args.checkpoint, words=args.words, template=args.template,
                                  ddim_steps=args.ddim_steps, seed=args.seed, limit=args.limit, threads=args.threads,
                                  conditions=args.conditions, baselines=not args.no_baselines,
                                  initial_noise_scale=args.initial_noise_scale, figure=args.figure, progress=True,
                                  closure=closure_choice(args), articulation_gain=articulation_choice(args))
    except (RealVoiceError, DatasetError, CheckpointError, ManifestError) as exc:
        raise SystemExit(f"realvoice: {exc}") from exc
    print(f"\n{result['words']} real words, K = {result['ddim_steps']}, closed = gap within {CLOSED_MM:g} mm of the "
          f"neutral face's\n")
    print(markdown(result))
    if "silence_dynamics" in result:
        print("\nthe model in silence (lips, mm per frame):", json.dumps({k: round(v, 3) for k, v in result["silence_dynamics"].items()}))
    if args.json:
        write_json_atomic(args.json, result)
    return 0
