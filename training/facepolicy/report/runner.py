"""Train and evaluate every variant, one run folder each, resumable: a finished run is never
redone, an interrupted training continues from its checkpoint, and an evaluation is redone only
when the evaluation protocol changed.

    runs/report/protocol.json          which test sequences, noise seeds, figure picks
    runs/report/<variant>-s<seed>/     run.json (what was asked), last.pt, metrics.jsonl, train.log,
                                       eval.json (per-sequence numbers), eval.npz (figure data),
                                       failed.json (when training stopped on a non-finite loss)
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..animation.visemes import VISEME_ID
from ..files import write_json_atomic
from ..evaluate.metrics import MeasureUnavailable, mouth_vertices
from .measures import measure_sequence, segments, trajectory_vertices
from .variants import Variant

# Viseme classes drawn in the contact sheet (Fig. 3 style): closure, labiodental, open, spread, rounded.
CONTACT_CLASSES = ("PP", "FF", "aa", "I", "U")


class RunMismatch(ValueError):
    """A run folder holds a run made with other settings; the message says what to do."""


@dataclass
class Plan:
    data: str
    runs: Path
    steps: int  # optimiser steps per trained run
    batch_size: int
    eval_sequences: int  # test sequences evaluated (evenly spread over the split's voices)
    fit_sequences: int  # training sequences the jawOpen heuristic is fitted on
    seed: int = 0
    seeds: int = 3
    threads: int = 1
    pool: int = 96  # training sequences held in memory per run (TrainConfig.pool)
    ddim_steps: int | None = None  # None: each model's own
    model_overrides: dict = field(default_factory=dict)  # applied to every variant (model size)
    mode: str = "full"


def protocol_digest(data) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


# --- the evaluation protocol ---------------------------------------------------------------------

def evenly_spread(ids: list[str], count: int) -> list[str]:
    """`count` ids at even spacing over the split (sorted by voice, so the voices keep their shares)."""
    if count >= len(ids):
        return list(ids)
    return [ids[int(i)] for i in np.round(np.linspace(0, len(ids) - 1, count)).astype(int)]


def make_protocol(ds, plan: Plan) -> dict:
    test = ds.ids("test")
    if not test:
        raise SystemExit(f"{plan.data}: the test split is empty; the report evaluates on it")
    ids = evenly_spread(test, plan.eval_sequences)
    seqs = {sid: ds[sid] for sid in ids}
    try:
        pair = list(mouth_vertices(getattr(ds, "template_asset", None)))
        mouth_note = ""
    except MeasureUnavailable as exc:
        pair, mouth_note = None, str(exc)

    # The figure clip: the 2-5 s test clip with the most bilabial closures (they show lip sync best).
    def closures(sid):
        vis = seqs[sid].viseme_ids
        return 0 if vis is None else sum(1 for k, _, _ in segments(vis) if k == VISEME_ID["PP"])

    frames = {sid: len(s.vertices) for sid, s in seqs.items()}
    # The whole-sequence variant's horizon must cover every test clip, not only the evaluated ones,
    # so that evaluating more sequences later never invalidates its training.
    meta = getattr(ds, "sequences", {})
    longest = max(int(meta[sid]["frames"]) if sid in meta else len(ds[sid].vertices) for sid in test)
    fps = float(ds.fps)
    candidates = [sid for sid in ids if 2.0 * fps <= frames[sid] <= 5.0 * fps] or ids
    figure_id = max(candidates, key=lambda sid: (closures(sid), -candidates.index(sid)))
    traj = trajectory_vertices(seqs[figure_id].vertices, np.asarray(ds.template), np.asarray(ds.lip), pair)

    # Contact sheet: for each class, the middle frame of its longest segment in the evaluated clips.
    picks = []
    for name in CONTACT_CLASSES:
        best = None
        for sid in ids:
            vis = seqs[sid].viseme_ids
            if vis is None:
                continue
            for k, a, b in segments(vis):
                if k == VISEME_ID[name] and (best is None or b - a > best[2]):
                    best = (sid, (a + b) // 2, b - a)
        if best:
            picks.append({"class": name, "id": best[0], "frame": int(best[1])})
    return {"data": str(plan.data), "ids": ids, "seed": plan.seed, "ddim_steps": plan.ddim_steps,
            "fit_sequences": plan.fit_sequences, "mouth_pair": pair, "mouth_note": mouth_note,
            "figure_id": figure_id, "trajectory_vertices": traj, "contact": picks, "longest_test_frames": longest}


def load_or_make_protocol(ds, plan: Plan) -> dict:
    plan.runs.mkdir(parents=True, exist_ok=True)
    path = plan.runs / "protocol.json"
    protocol = make_protocol(ds, plan)
    if path.is_file() and json.loads(path.read_text()) != protocol:
        print(f"{path}: the evaluation protocol changed; runs will be re-evaluated (trained models are kept)")
    write_json_atomic(path, protocol)
    return protocol


# --- training --------------------------------------------------------------------------------------

def run_spec(variant: Variant, run_seed: int, plan: Plan) -> dict:
    return {"variant": variant.slug, "seed": plan.seed + run_seed, "data": str(plan.data), "steps": plan.steps,
            "batch_size": max(1, plan.batch_size // variant.batch_divisor), "pool": plan.pool,
            "config": {**plan.model_overrides, **variant.overrides}}


def train_run(run_dir: Path, spec: dict, ds, plan: Plan) -> dict:
    """Train (or continue training) one run; returns its status."""
    from ..model.checkpoint import read_checkpoint
    from ..training.config import TrainConfig
    from ..training.train import train

    run_dir.mkdir(parents=True, exist_ok=True)
    spec_file, last, failed = run_dir / "run.json", run_dir / "last.pt", run_dir / "failed.json"
    if spec_file.is_file():
        old = json.loads(spec_file.read_text())
        if old != spec:
            diff = ", ".join(f"{k}: {old.get(k)!r} -> {spec[k]!r}" for k in spec if old.get(k) != spec[k])
            raise RunMismatch(f"{run_dir}: made with other settings ({diff}); pass another --runs folder, or "
                              f"delete {run_dir} to retrain it")
    if failed.is_file():
        return json.loads(failed.read_text())
    if last.is_file():
        state = read_checkpoint(last)
        if state["step"] >= spec["steps"]:
            return {"status": "trained", "step": state["step"], "trained_s": state.get("trained_s", 0.0)}
    write_json_atomic(spec_file, spec)
    # Validation, loss plot and checkpoint a few times a run (every step would dominate a short one).
    every = min(250, spec["steps"] // 4) if spec["steps"] >= 40 else spec["steps"]
    tc = TrainConfig(data=spec["data"], out=str(run_dir), model=spec["config"], steps=spec["steps"],
                     batch_size=spec["batch_size"], seed=spec["seed"], threads=plan.threads, pool=plan.pool,
                     val_every=every, ckpt_every=every, log_every=max(1, min(25, every)), resume=last.is_file(),
                     **({"warmup": max(1, spec["steps"] // 5)} if spec["steps"] < 100 else {}))
    if not last.is_file() and (run_dir / "metrics.jsonl").is_file():  # left by a start interrupted before its first checkpoint
        (run_dir / "metrics.jsonl").unlink()
    with open(run_dir / "train.log", "a") as log, contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        rc = train(ds, tc)
    if rc != 0:
        state = read_checkpoint(last) if last.is_file() else {}
        status = {"status": "failed", "reason": f"training stopped on a non-finite loss (see {run_dir / 'train.log'})",
                  "step": state.get("step", 0)}
        write_json_atomic(failed, status)
        return status
    state = read_checkpoint(last)
    return {"status": "trained", "step": state["step"], "trained_s": state.get("trained_s", 0.0)}


# --- evaluation ------------------------------------------------------------------------------------

def noise_seed(plan_seed: int, run_seed: int, index: int) -> int:
    return plan_seed * 1_000_003 + run_seed * 10_007 + index


def evaluate_run(run_dir: Path, variant: Variant, run_seed: int, protocol: dict, ds, plan: Plan) -> dict:
    """Per-sequence numbers of one run (cached in eval.json while protocol and checkpoint stay)."""
    import torch

    from ..contract.windows import policy_steps

    protocol_id = protocol_digest(protocol)
    run_dir.mkdir(parents=True, exist_ok=True)
    eval_file = run_dir / "eval.json"
    last = Path(variant.checkpoint) if variant.kind == "checkpoint" else run_dir / "last.pt"
    stamp = None
    if variant.kind in ("trained", "checkpoint"):
        if not last.is_file():
            raise SystemExit(f"{last}: no such checkpoint to evaluate")
        stamp = f"{last.stat().st_size}:{last.stat().st_mtime_ns}"
        if variant.initial_noise_scale is not None:
            stamp += f":noise {variant.initial_noise_scale:g}"
        if variant.ddim_steps is not None:
            stamp += f":steps {variant.ddim_steps}"
    if eval_file.is_file():
        cached = json.loads(eval_file.read_text())
        if cached.get("protocol") == protocol_id and cached.get("checkpoint") == stamp:
            return cached
    torch.set_num_threads(plan.threads)
    pair = tuple(protocol["mouth_pair"]) if protocol["mouth_pair"] else None
    predict, cfg, info = _predictor(variant, run_dir, run_seed, protocol, ds, plan)
    per, clamped, infer_s, steps = [], 0, 0.0, 0
    figure = {}
    for i, sid in enumerate(protocol["ids"]):
        seq = ds[sid]
        t0 = time.perf_counter()
        frames, c = predict(seq, i)
        infer_s += time.perf_counter() - t0
        clamped += c
        if cfg is not None:
            steps += policy_steps(cfg, len(seq.vertices))
        m = measure_sequence(frames, seq, ds, pair)
        m["id"], m["frames"] = sid, len(seq.vertices)
        per.append(m)
        if sid == protocol["figure_id"]:
            figure["trajectory"] = frames[:, [t["vertex"] for t in protocol["trajectory_vertices"]]]
            if pair:
                figure["opening"] = frames[:, pair[0], 1] - frames[:, pair[1], 1]
        for k, pick in enumerate(protocol["contact"]):
            if pick["id"] == sid:
                figure[f"contact_{k}"] = frames[pick["frame"]]
    result = {"protocol": protocol_id, "checkpoint": stamp, "variant": variant.slug, "run_seed": run_seed,
              "per_sequence": per, "clamped_actions": clamped, "inference_s": infer_s, "policy_steps": steps, **info}
    if variant.kind in ("trained", "checkpoint"):
        from .streaming import stream_offline_difference

        seq = ds[protocol["figure_id"]]
        result["stream_vs_offline_max_abs_m"] = stream_offline_difference(
            info["runtime"], seq.audio, noise_seed(plan.seed, run_seed, 0), block=128, n_frames=len(seq.vertices))
    result.pop("runtime", None)
    tmp = run_dir / f"eval.tmp{os.getpid()}.npz"
    np.savez_compressed(tmp, **{k: np.asarray(v, np.float32) for k, v in figure.items()})
    os.replace(tmp, run_dir / "eval.npz")
    write_json_atomic(eval_file, result)
    return result


def _predictor(variant: Variant, run_dir: Path, run_seed: int, protocol: dict, ds, plan: Plan):
    """(predict(seq, index) -> (frames, clamped actions), model config or None, run info)."""
    tmpl = np.asarray(ds.template, np.float32)
    if variant.kind == "static":
        return (lambda seq, i: (np.repeat(tmpl[None], len(seq.vertices), 0), 0)), None, {}
    if variant.kind == "jaw":
        from ..evaluate.baselines import JawHeuristic

        asset = getattr(ds, "template_asset", None)
        if asset is None or "jawOpen" not in asset.morph_names:
            raise MeasureUnavailable("the jawOpen heuristic needs the template's jawOpen target")
        jaw = JawHeuristic.for_head(tmpl, asset, ds.sample_rate, ds.fps)
        fit_ids = jaw.fit_on_split(ds, plan.fit_sequences, plan.seed)
        return ((lambda seq, i: (jaw.predict(seq.audio, len(seq.vertices)), 0)), None,
                {"gain": jaw.gain, "range_db": jaw.range_db, "fit_sequences": len(fit_ids)})
    from ..contract.runtimes import TorchRuntime
    from ..contract.stream import gaussian_noise, run_stream
    from ..model.checkpoint import load_model, read_checkpoint
    from ..model.face_policy import count_parameters

    path = Path(variant.checkpoint) if variant.kind == "checkpoint" else run_dir / "last.pt"
    state = read_checkpoint(path)
    model = load_model(path)
    if not np.allclose(model.template.numpy(), tmpl, atol=1e-6):
        raise SystemExit(f"{path}: the model's template is not the dataset's; metrics would be meaningless")
    rt = TorchRuntime(model)
    k = plan.ddim_steps or variant.ddim_steps or model.cfg.ddim_steps
    seed = plan.seed + run_seed

    def predict(seq, i):
        res = run_stream(rt, seq.audio, ddim_steps=k, noise=gaussian_noise(noise_seed(plan.seed, run_seed, i)),
                         n_frames=len(seq.vertices), initial_noise_scale=variant.initial_noise_scale)
        return res.frames, res.clamped_actions

    info = {"train_steps": state["step"], "trained_s": state.get("trained_s", 0.0), "ddim_steps": k,
            "initial_noise_scale": (variant.initial_noise_scale if variant.initial_noise_scale is not None
                                    else model.cfg.initial_noise_scale),
            "parameters": count_parameters(model), "seed": seed, "runtime": rt,
            "config": {key: val for key, val in model.cfg.to_dict().items()
                       if key in ("horizon", "n_obs", "n_act", "representation", "decoder", "whole_sequence", "beta",
                                  "loss_diff", "loss_rec", "loss_vel", "loss_lip")}}
    return predict, model.cfg, info
