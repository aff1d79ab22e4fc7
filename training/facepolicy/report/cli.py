"""`facepolicy report`: train and evaluate every variant of the quality report, then write
reports/quality.md and its figures. Run from the repository root.

    facepolicy report            # full mode (hours on 2 CPU cores; resumable: rerun to continue)
    facepolicy report --quick    # a smoke test of every variant, in minutes

Each run keeps its own folder under --runs; what is finished is never redone, so an interrupted
report continues where it stopped, and `--variants full,regression` runs only those rows.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from ..cores import passive_omp_wait

# Sized for the budget of 2.5 h on 2 shared CPU cores (0.75 s per training step measured
# there under load): 16 trained runs x 600 steps, plus evaluation of 60 test sequences each
# (evaluation is a third of a run's time; 60 keeps every test voice at 7-8 sequences).
FULL = {"steps": 600, "eval_sequences": 60, "fit_sequences": 60, "runs": "runs/report"}
QUICK = {"steps": 30, "eval_sequences": 12, "fit_sequences": 10, "runs": "runs/report-quick"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", default="data/corpus-default", help="dataset folder (its test split is evaluated)")
    p.add_argument("--quick", action="store_true",
                   help=f"smoke test: {QUICK['steps']} steps per variant, {QUICK['eval_sequences']} test sequences, "
                        f"runs in {QUICK['runs']}/")
    p.add_argument("--runs", default=None, help=f"run folders (default {FULL['runs']}, quick: {QUICK['runs']})")
    p.add_argument("--out", default="reports", help="where quality.md and the figures go")
    p.add_argument("--steps", type=int, default=None, help=f"optimiser steps per trained run (default {FULL['steps']})")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--eval-sequences", type=int, default=None,
                   help=f"test sequences evaluated (default {FULL['eval_sequences']}; more than the split = all)")
    p.add_argument("--fit-sequences", type=int, default=None, help="training sequences the jawOpen heuristic is fitted on")
    p.add_argument("--seeds", type=int, default=3, help="training seeds of the full model, regression and w/o action")
    p.add_argument("--seed", type=int, default=0, help="base seed of training, noise, fitting and the bootstrap")
    p.add_argument("--ddim-steps", type=int, default=None, help="DDIM steps at evaluation (default: each model's)")
    p.add_argument("--model-config", default=None,
                   help="JSON file of model-config overrides applied to every variant (e.g. smaller sizes)")
    p.add_argument("--variants", default=None, help="comma-separated subset to run now, e.g. full,regression "
                                                    "(the report still lists every variant)")
    p.add_argument("--shipped", default=None, metavar="CHECKPOINT",
                   help="also evaluate this training checkpoint (e.g. runs/default/last.pt) under the same protocol")
    p.add_argument("--initial-noise-scale", type=float, default=None, metavar="S",
                   help="DDIM starting-noise scale of --shipped (default: the shipped models/default manifest's "
                        "scheduler.initial_noise_scale, i.e. the checkpoint sampled as the browser samples it)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--pool", type=int, default=96, help="training sequences each run holds in memory (train --pool)")


def make_plan(args):
    from .runner import Plan

    base = QUICK if args.quick else FULL
    pick = lambda name: getattr(args, name) if getattr(args, name) is not None else base[name]
    overrides = json.loads(Path(args.model_config).read_text()) if args.model_config else {}
    return Plan(data=args.data, runs=Path(pick("runs")), steps=pick("steps"), batch_size=args.batch_size,
                eval_sequences=pick("eval_sequences"), fit_sequences=pick("fit_sequences"), seed=args.seed,
                seeds=args.seeds, threads=args.threads, pool=args.pool, ddim_steps=args.ddim_steps, model_overrides=overrides,
                mode="quick" if args.quick else ("full" if (pick("steps"), pick("eval_sequences")) ==
                                                  (FULL["steps"], FULL["eval_sequences"]) else "custom"))


def shipped_sampling(given_noise_scale: float | None) -> tuple[float, int]:
    """(starting-noise scale, DDIM steps) of the shipped models/default manifest, which is how the
    browser samples the shipped model; `given_noise_scale` (--initial-noise-scale) replaces the first."""
    if given_noise_scale is not None and not 0.0 < given_noise_scale <= 1.0:
        raise SystemExit(f"--initial-noise-scale must be in (0, 1], got {given_noise_scale:g}")
    from ..contract.manifest import Contract, read_manifest
    from ..template import SHIPPED_TEMPLATE

    c = Contract.from_manifest(read_manifest(SHIPPED_TEMPLATE))
    return (c.initial_noise_scale if given_noise_scale is None else given_noise_scale), c.ddim_steps


def command_line(args, plan) -> str:
    parts = ["facepolicy report"] + (["--quick"] if args.quick else [])
    parts += [f"--data {plan.data}", f"--runs {plan.runs}", f"--out {args.out}", f"--seed {plan.seed}"]
    for flag, value, default in (("--steps", args.steps, None), ("--eval-sequences", args.eval_sequences, None),
                                 ("--fit-sequences", args.fit_sequences, None), ("--batch-size", args.batch_size, 32),
                                 ("--seeds", args.seeds, 3), ("--pool", args.pool, 96),
                                 ("--ddim-steps", args.ddim_steps, None),
                                 ("--model-config", args.model_config, None), ("--shipped", args.shipped, None),
                                 ("--initial-noise-scale", args.initial_noise_scale, None)):
        if value != default:
            parts.append(f"{flag} {value}")
    return " ".join(parts)


def run(args) -> int:
    passive_omp_wait()
    from ..datasets import open_dataset
    from ..evaluate.metrics import MeasureUnavailable
    from .runner import (
        evaluate_run,
        load_or_make_protocol,
        run_spec,
        train_run,
        write_json_atomic,
    )
    from .variants import all_variants, select, shipped_variant

    t_start = time.time()
    plan = make_plan(args)
    ds = open_dataset(plan.data)
    protocol = load_or_make_protocol(ds, plan)
    variants = all_variants(protocol["longest_test_frames"], plan.seeds)
    chosen = list(select(variants, args.variants))
    if args.shipped:
        variants.append(shipped_variant(args.shipped, *shipped_sampling(args.initial_noise_scale)))
        chosen.append(variants[-1])
    for v in chosen:
        for run_seed, name in enumerate(v.run_names()):
            run_dir = plan.runs / name
            if v.kind == "trained":
                t0 = time.time()
                status = train_run(run_dir, run_spec(v, run_seed, plan), ds, plan)
                if status["status"] != "trained":
                    print(f"{name}: {status['status']} ({status.get('reason', '')})")
                    continue
                print(f"{name}: trained {status['step']} steps ({time.time() - t0:.0f} s here)", flush=True)
            try:
                t0 = time.time()
                evaluate_run(run_dir, v, run_seed, protocol, ds, plan)
                print(f"{name}: evaluated ({time.time() - t0:.0f} s)", flush=True)
            except MeasureUnavailable as exc:
                run_dir.mkdir(parents=True, exist_ok=True)
                write_json_atomic(run_dir / "unavailable.json", {"reason": str(exc)})
                print(f"{name}: unavailable: {exc}")
    path = write_report(args, plan, ds, protocol, variants)
    print(f"wrote {path} ({(time.time() - t_start) / 60:.1f} min)")
    return 0


def scaling_stats(ds, ids: list[str]) -> dict:
    """How far Λ = exp(-β ||D||²) is from 1 on real data at the default β."""
    import numpy as np

    from ..contract import actions as A
    from ..model.config import ModelConfig

    cfg = ModelConfig()
    tmpl = np.asarray(ds.template, np.float32)
    r = np.concatenate([A.frame_norms(A.displacements(np.concatenate([tmpl[None], ds[i].vertices]), tmpl, cfg.leak))
                        for i in ids])
    lam = np.exp(-cfg.beta * r**2)
    return {"beta": cfg.beta, "min": float(lam.min()), "median": float(np.median(lam))}


def _step_s(e: dict) -> float:
    return e["trained_s"] / max(e["train_steps"], 1)


def _eval_s(e: dict) -> float:
    return e["inference_s"] / max(len(e["per_sequence"]), 1)


def full_mode_seconds(results, eval_speed, step_speed) -> float:
    """Compute seconds of the full mode: every run of every variant, evaluated at eval_speed(result)
    seconds per sequence and, when trained, trained at step_speed(result) seconds per step."""
    total = 0.0
    for r in results.values():
        if not r.runs:
            continue
        runs = len(r.variant.run_names())
        total += runs * eval_speed(r) * FULL["eval_sequences"]
        if r.variant.kind == "trained":
            total += runs * step_speed(r) * FULL["steps"]
    return total


def full_mode_estimate(results, plan) -> str:
    """Hours the full mode would take here, from this run's measured per-variant speeds."""
    import numpy as np

    trained = [(slug, np.mean([_step_s(e) for e in r.runs])) for slug, r in results.items()
               if r.runs and r.variant.kind == "trained"]
    if not trained:
        return ""
    total = full_mode_seconds(results, lambda r: np.mean([_eval_s(e) for e in r.runs]),
                              lambda r: np.mean([_step_s(e) for e in r.runs]))
    return (f"**Full mode on this machine, estimated from these speeds**: about {total / 3600:.1f} h "
            f"({FULL['steps']} steps per run, {FULL['eval_sequences']} test sequences; measured training speeds: "
            f"{'; '.join(f'{slug} {sps:.2f} s/step' for slug, sps in trained)}). Speeds measured while other work "
            "shared the cores make this an upper bound.")


def uncontended_estimate(results, plan) -> str:
    """What the full mode costs when each run has a core: the report's runs share two cores with
    whatever else runs, and their measured speeds spread several-fold with it. Each model size is
    timed at the fastest step it reached in this report."""
    speeds = [_step_s(e) for r in results.values() if r.variant.kind == "trained" for e in r.runs]
    if not speeds:
        return ""
    fastest: dict[int, float] = {}
    for r in results.values():
        for e in r.runs if r.variant.kind == "trained" else []:
            size = int(e.get("parameters", 0))
            fastest[size] = min(fastest.get(size, float("inf")), _step_s(e))
    total = full_mode_seconds(results, lambda r: min(_eval_s(e) for e in r.runs),
                              lambda r: fastest[int(r.runs[0].get("parameters", 0))])
    return (f"Training speed varied {min(speeds):.2f}–{max(speeds):.2f} s/step with what else shared the two cores. "
            f"At each model size's fastest measured speed, the full mode takes about {total / 3600:.1f} h of compute "
            f"here: about {total / 7200:.1f} h as two processes with a core each (`--variants` splits the rows).")


def write_report(args, plan, ds, protocol, variants) -> Path:
    from . import figures
    from .markdown import Context, write
    from .results import collect
    from .runner import protocol_digest, write_json_atomic

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = collect(plan.runs, variants, protocol_digest(protocol), plan.seed)
    drawn: dict[str, str] = {}
    any_model = any(r.ok and r.figures for r in results.values())
    if any_model:
        figures.trajectories(out / "trajectories.png", ds, protocol, results)
        drawn["trajectories"] = "trajectories.png"
    else:
        drawn["trajectories"] = "no model evaluated yet"
    if protocol["mouth_pair"]:
        figures.mouth_opening(out / "mouth-opening.png", figures.gt_opening_by_class(ds, protocol), results)
        drawn["mouth-opening"] = "mouth-opening.png"
    else:
        drawn["mouth-opening"] = f"not drawn: {protocol['mouth_note']}"
    if not protocol["contact"] or not hasattr(ds, "template_asset") or not hasattr(ds, "manifest"):
        drawn["contact-sheet"] = "not drawn: needs viseme labels and the template mesh of a facepolicy corpus"
    elif any_model:
        figures.contact_sheet(out / "contact-sheet.png", ds, protocol, results)
        drawn["contact-sheet"] = "contact-sheet.png"
    else:
        drawn["contact-sheet"] = "no model evaluated yet"
    seconds = sum(len(ds[i].vertices) for i in protocol["ids"]) / float(ds.fps)
    ctx = Context(mode=plan.mode, command=command_line(args, plan), data=str(plan.data),
                  split_sizes={s: len(ds.ids(s)) for s in ("train", "val", "test")}, evaluated=len(protocol["ids"]),
                  evaluated_seconds=seconds, steps=plan.steps, batch_size=plan.batch_size, seeds=plan.seeds,
                  seed=plan.seed, model_sizes=plan.model_overrides,
                  ddim=f"{plan.ddim_steps} steps" if plan.ddim_steps else "with each model's own step count",
                  scaling=scaling_stats(ds, protocol["ids"]), figures=drawn,
                  estimate=full_mode_estimate(results, plan) if plan.mode != "full" else uncontended_estimate(results, plan),
                  compute_s=sum(e["inference_s"] + (e.get("trained_s", 0.0) if r.variant.kind == "trained" else 0.0)
                                for r in results.values() for e in r.runs),
                  fps=float(ds.fps))
    text = write(ctx, results, protocol)
    path = out / "quality.md"
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)
    summary = {slug: {"status": r.status, **{m: s.mean for m, s in r.summary.items()}} for slug, r in results.items()}
    write_json_atomic(out / "summary.json", {"mode": plan.mode, "results": summary})
    return path
