"""`facepolicy eval`: metrics of a model on a dataset split, next to the static template and the
loudness -> jawOpen heuristic. The model runs through the reference streaming loop (closed loop,
exactly as in the browser), from the exported ONNX folder or a training checkpoint.

    facepolicy eval --model models/default --data data/corpus-default --split test --json runs/default/eval.json
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..contract.stream import add_sampling_arguments
from ..cores import passive_omp_wait
from .sources import add_loop_arguments, add_source_arguments

UNITS = {"mve": ("MVE (mm)", 1e3), "lve": ("LVE (mm²)", 1e6), "fdd": ("FDD (mm², abs)", 1e6),
         "ufve": ("UFVE (mm)", 1e3), "lip_jerk": ("lip jerk (m/s³)", 1.0)}


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_source_arguments(p)
    add_sampling_arguments(p)
    add_loop_arguments(p)
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--split", default="test", choices=["train", "val", "test"])
    p.add_argument("--limit", type=int, default=None, help="evaluate only the first N sequences of the split")
    p.add_argument("--stride", type=int, default=1, help="evaluate every Nth sequence (a quick, still mixed subset)")
    p.add_argument("--template", default=None,
                   help="template folder for the jawOpen heuristic (default: the model's or the shipped head)")
    p.add_argument("--fit-sequences", type=int, default=60, help="training sequences used to fit the heuristic")
    p.add_argument("--no-baselines", action="store_true")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="write all numbers to this JSON file")


def markdown_table(results: dict[str, dict]) -> str:
    keys = list(UNITS)
    lines = ["| method | " + " | ".join(UNITS[k][0] for k in keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for name, r in results.items():
        lines.append(f"| {name} | " + " | ".join(f"{r[k] * UNITS[k][1]:.4g}" for k in keys) + " |")
    return "\n".join(lines)


def summarise(ids, per: list[dict], **extra) -> dict:
    """Means over all sequences, `extra`, and the means per voice family ('espeak-en-US-m3/0004' ->
    'espeak': the synthesis engine that made the voice)."""
    from .metrics import aggregate

    groups: dict[str, list] = {}
    for sid, m in zip(ids, per):
        groups.setdefault(sid.split("/")[0].split("-")[0], []).append(m)
    return {**aggregate(per), **extra, "by_voice_family": {k: aggregate(v) for k, v in sorted(groups.items())}}


def evaluate_runtime(runtime, ds, ids, ddim_steps, seed, progress=True, initial_noise_scale=None):
    from tqdm import tqdm

    from ..contract.stream import gaussian_noise, run_stream
    from .metrics import sequence_metrics

    per, clamped = [], 0
    for i, sid in enumerate(tqdm(ids, desc="model", disable=not progress)):
        seq = ds[sid]
        res = run_stream(runtime, seq.audio, ddim_steps=ddim_steps, noise=gaussian_noise(seed + i),
                         n_frames=len(seq.vertices), initial_noise_scale=initial_noise_scale)
        clamped += res.clamped_actions
        per.append(sequence_metrics(res.frames, seq.vertices, np.asarray(ds.template), ds.lip, ds.upper_face, ds.fps))
    return summarise(ids, per, clamped_actions=clamped)


def evaluate_baselines(ds, ids, template_asset, fit_sequences, seed):
    from .baselines import JawHeuristic
    from .metrics import sequence_metrics

    tmpl = np.asarray(ds.template, np.float32)
    heuristic = JawHeuristic.for_head(tmpl, template_asset, ds.sample_rate, ds.fps)
    heuristic.fit_on_split(ds, fit_sequences, seed)
    static, loud = [], []
    for sid in ids:
        seq = ds[sid]
        for out, pred in ((static, np.repeat(tmpl[None], len(seq.vertices), 0)),
                          (loud, heuristic.predict(seq.audio, len(seq.vertices)))):
            out.append(sequence_metrics(pred, seq.vertices, tmpl, ds.lip, ds.upper_face, ds.fps))
    return {"static template": summarise(ids, static),
            "loudness → jawOpen": {**summarise(ids, loud), "gain": heuristic.gain, "range_db": heuristic.range_db}}


def run(args) -> int:
    passive_omp_wait()
    from ..datasets import open_dataset
    from ..files import write_json_atomic
    from ..template import SHIPPED_TEMPLATE, load_template
    from .sources import articulation_choice, closure_choice, loop_of, open_policy, with_articulation, with_closure

    ds = open_dataset(args.data)
    ids = ds.ids(args.split)[:: args.stride]
    ids = ids[: args.limit] if args.limit else ids
    if not ids:
        raise SystemExit(f"{args.data}: split {args.split!r} is empty")
    runtime, kind = open_policy(args.model or args.checkpoint, args.threads)
    if kind == "onnx":
        name, template_dir = f"3DFacePolicy ({Path(args.model).name})", args.template or args.model
    else:
        name, template_dir = f"3DFacePolicy ({args.checkpoint})", args.template or SHIPPED_TEMPLATE
    if runtime.template.shape != np.asarray(ds.template).shape or not np.allclose(runtime.template, ds.template, atol=1e-6):
        raise SystemExit(f"{args.data}: the dataset's template is not the model's template; metrics would be meaningless")
    from .conditions import RealVoiceError

    try:
        asset = load_template(template_dir)
        runtime = with_articulation(with_closure(runtime, asset, closure_choice(args)), asset, articulation_choice(args))
    except RealVoiceError as exc:
        raise SystemExit(f"eval: {exc}") from exc
    loop = loop_of(runtime)
    guidance, articulation = loop["closure_guidance"], loop["articulation"]
    steps = args.ddim_steps or runtime.contract.ddim_steps
    name += f", closure guidance {guidance[0]:g}-{guidance[1]:g}" if guidance else ""
    name += f", articulation gain {articulation[0]:g}" if articulation else ""
    results = {f"{name}, K={steps}": evaluate_runtime(runtime, ds, ids, steps, args.seed,
                                                      initial_noise_scale=args.initial_noise_scale)}
    if not args.no_baselines:
        template_asset = load_template(template_dir)
        results.update(evaluate_baselines(ds, ids, template_asset, args.fit_sequences, args.seed))
    print(f"\n{args.split} split of {args.data}: {len(ids)} sequences\n")
    print(markdown_table(results))
    families = sorted({f for r in results.values() for f in r.get("by_voice_family", {})})
    if len(families) > 1:
        for fam in families:
            print(f"\nvoices made by {fam}:\n")
            print(markdown_table({k: r["by_voice_family"][fam] for k, r in results.items() if fam in r.get("by_voice_family", {})}))
    if args.json:
        write_json_atomic(args.json, {"data": args.data, "split": args.split, "sequences": len(ids),
                                      "ddim_steps": steps, **loop, "results": results})
    return 0
