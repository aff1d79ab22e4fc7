"""`facepolicy distill-encoder`: a small convolutional audio encoder (model/encoders.AudioEncoder)
learns to give the features that an exported model's audio encoder gives, on the step windows
that training draws, and the folder is written again with it as audio_encoder.onnx. The
perception, the denoiser and the closure detector stay byte for byte and read the student's
features as they read the teacher's; the contract does not change (same window in, same features
out). The point is the cost of a step: Whisper re-encodes the whole window at every step, the
student is a few convolutions over a log-mel (docs/encoders.md, "A student of Whisper").

Long runs resume: the drawn windows (as log-mels) and the teacher's features are cached in
`--work`, and the student is checkpointed there every few minutes; run the same command again."""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np

GRAPH_FILE = "audio_encoder.onnx"
CHECKPOINT_EVERY_S = 120


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="exported model folder whose audio encoder is the teacher")
    p.add_argument("--data", required=True, help="corpus the windows are drawn from (its train split; val for the report)")
    p.add_argument("--data-mix", default=None, help="other corpora and their shares, e.g. data/corpus-real=0.5")
    p.add_argument("--out", required=True, help="model folder to write (the model with the student encoder)")
    p.add_argument("--work", required=True, help="folder for the cached windows and the student's checkpoint (resumable)")
    p.add_argument("--windows", type=int, default=30000, help="training windows drawn")
    p.add_argument("--val-windows", type=int, default=1500)
    p.add_argument("--minutes", type=float, default=30.0, help="training-time budget (cosine schedule over it)")
    p.add_argument("--steps", type=int, default=0, help="a budget of optimiser steps instead of minutes (0: minutes)")
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--channels", type=int, default=128, help="width of the student's convolutions")
    p.add_argument("--dilations", default="1,2,4,8,16,1", help="the student's residual blocks, one dilation each (50 fps)")
    p.add_argument("--closure-weight", type=float, default=0.0,
                   help="for a model with closure guidance: rows where its detector hears /p b m/ in the teacher's "
                        "features (or beside them) weigh 1 + this in the loss, so that the detector still hears them")
    p.add_argument("--silence-pad", type=float, default=0.5, help="share of draws padded with silence, as in training")
    p.add_argument("--augment", type=float, default=0.8, help="share of draws microphone-augmented, as in training")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)


def parse_dilations(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        values = ()
    if not values or any(v < 1 for v in values):
        raise SystemExit(f"distill-encoder: --dilations {text!r}: give positive integers separated by commas, e.g. 1,2,4,1")
    return values


def make_student(runtime, channels: int, dilations: tuple[int, ...], seed: int):
    """The student: the scratch encoder's layers with the teacher's window, frame centres and width."""
    import torch

    from ..contract.windows import feature_positions
    from ..model.encoders import AudioEncoder

    contract = runtime.contract
    width = runtime.manifest["graphs"]["audio_encoder"]["outputs"][0]["shape"][-1]
    torch.manual_seed(seed)
    return AudioEncoder(contract.audio_window, feature_positions(contract), width, contract.sample_rate,
                        channels=channels, dilations=dilations)


def draw_pairs(runtime, student, ds, split: str, n: int, seed: int, silence_pad: float, augment: float):
    """(log-mels (N, n_mels, M), teacher features (N, H, A)) of `n` step windows of `split`. The
    student's log-mel has no weights, so it is computed once here rather than at every epoch."""
    import torch

    from ..contract.windows import audio_window
    from .batches import step_draws

    session = runtime.sessions["audio_encoder"]
    mels, feats = [], []
    rng = np.random.default_rng(seed)
    for draws in step_draws(ds, split, n, rng, silence_pad, augment):
        audio = np.stack([audio_window(runtime.contract, seq.audio, cf) for seq, cf in draws]).astype(np.float32)
        feats.append(session.run(None, {"audio": audio})[0])
        with torch.no_grad():
            mels.append(student.logmel(torch.from_numpy(audio)).numpy())
        done = sum(len(f) for f in feats)
        if done % 1024 < len(draws):
            print(f"drew {done}/{n} {split} windows", flush=True)
    return np.concatenate(mels).astype(np.float32), np.concatenate(feats).astype(np.float32)


def cached_pairs(args, runtime, student, ds, settings: dict, work: Path) -> dict[str, np.ndarray]:
    """The training and validation pairs, drawn once and cached in `work` under a key of the
    settings that decide them."""
    key = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]
    path = work / f"pairs-{key}.npz"
    if path.is_file():
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    pairs = {}
    pairs["mel"], pairs["target"] = draw_pairs(runtime, student, ds, "train", args.windows, args.seed,
                                               args.silence_pad, args.augment)
    if ds.ids("val"):
        pairs["val_mel"], pairs["val_target"] = draw_pairs(runtime, student, ds, "val", args.val_windows,
                                                           args.seed + 1, 0.0, 0.0)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, **pairs)
    tmp.replace(path)  # a run stopped while writing leaves no half cache behind
    return pairs


def unexplained_share(student, mel: np.ndarray, target: np.ndarray, scale: np.ndarray) -> float:
    """Mean squared error of the student over the teacher's per-channel variance (0 = identical)."""
    return float(np.mean(((student_features(student, mel) - target) / scale) ** 2))


def closure_probabilities(runtime, features: np.ndarray, batch: int = 512) -> np.ndarray:
    """(N, H) the model's closure detector on features (N, H, A)."""
    session = runtime.sessions["closure"]
    return np.concatenate([session.run(None, {"audio_features": features[i:i + batch]})[0]
                           for i in range(0, len(features), batch)])


def row_weights(runtime, target: np.ndarray, closure_weight: float) -> np.ndarray:
    """(N, H): 1 + closure_weight x the detector's probability on the teacher's features, taken
    as the largest over each row and its neighbours (the detector reads them too)."""
    p = closure_probabilities(runtime, target)
    padded = np.pad(p, ((0, 0), (1, 1)))
    near = np.maximum(np.maximum(padded[:, :-2], padded[:, 2:]), p)
    return (1.0 + closure_weight * near).astype(np.float32)


def student_features(student, mel: np.ndarray, batch: int = 256) -> np.ndarray:
    import torch

    with torch.no_grad():
        return np.concatenate([student.from_logmel(torch.from_numpy(mel[i:i + batch])).numpy()
                               for i in range(0, len(mel), batch)])


def closure_agreement(runtime, student, mel: np.ndarray, target: np.ndarray) -> float:
    """Rows where the detector fires (p > 0.5) on the teacher's or the student's features: the
    share on which it fires on both (1 = the student changes nothing the detector decides)."""
    teacher = closure_probabilities(runtime, target) > 0.5
    pupil = closure_probabilities(runtime, student_features(student, mel)) > 0.5
    return float((teacher & pupil).sum() / max((teacher | pupil).sum(), 1))


def train_student(student, pairs: dict, args, settings: dict, work: Path, runtime) -> dict:
    """Adam on the teacher-normalised squared error (rows weighted by --closure-weight), cosine
    over the budget; resumes from `work`/student.pt when its settings match."""
    import torch

    from .train import lr_at

    scale = pairs["target"].std(axis=(0, 1)).astype(np.float32) + 1e-3
    opt = torch.optim.Adam(student.parameters(), lr=args.lr)
    ckpt = work / "student.pt"
    step, trained_s = 0, 0.0
    if ckpt.is_file():
        state = torch.load(ckpt, weights_only=False)
        if state["settings"] != settings:
            raise SystemExit(f"distill-encoder: {ckpt} is a student of other settings; use another --work "
                             "or delete the file to start again")
        student.load_state_dict(state["student"])
        opt.load_state_dict(state["opt"])
        step, trained_s = state["step"], state["trained_s"]
        print(f"resumed at step {step} ({trained_s / 60:.1f} minutes trained)")

    def save():
        torch.save({"student": student.state_dict(), "opt": opt.state_dict(), "step": step,
                    "trained_s": trained_s, "settings": settings}, work / "student.tmp.pt")
        (work / "student.tmp.pt").replace(ckpt)

    mel, target = torch.from_numpy(pairs["mel"]), torch.from_numpy(pairs["target"])
    w = torch.from_numpy(1.0 / scale)
    rows = torch.from_numpy(row_weights(runtime, pairs["target"], args.closure_weight)) if args.closure_weight else None
    rng = np.random.default_rng(args.seed + 2 + step)  # a resumed run draws new batches, not the same ones again
    budget_s, last_save = args.minutes * 60, time.time()

    def progress() -> float:
        return step / args.steps if args.steps else trained_s / budget_s

    student.train()
    while progress() < 1:
        t0 = time.time()
        for g in opt.param_groups:
            g["lr"] = lr_at(step, progress(), args.lr, args.lr * 0.01, min(100, args.steps // 10 or 100))
        idx = torch.from_numpy(rng.integers(0, len(mel), args.batch))
        err = (((student.from_logmel(mel[idx]) - target[idx]) * w) ** 2).mean(dim=2)  # (B, H)
        loss = err.mean() if rows is None else (err * rows[idx]).sum() / rows[idx].sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        trained_s += time.time() - t0
        if not math.isfinite(loss.item()):
            raise SystemExit(f"distill-encoder: the loss became {loss.item()} at step {step}; lower --lr")
        if step % 200 == 0:
            print(f"step {step} loss {loss.item():.4f} lr {opt.param_groups[0]['lr']:.2e} "
                  f"{trained_s / 60:.1f} min, {progress():.0%} done", flush=True)
        if time.time() - last_save > CHECKPOINT_EVERY_S:
            save()
            last_save = time.time()
    save()
    student.eval()
    report = {"steps": step, "trained_minutes": round(trained_s / 60, 1),
              "train_unexplained": unexplained_share(student, pairs["mel"][:2000], pairs["target"][:2000], scale)}
    if "val_mel" in pairs:
        report["val_unexplained"] = unexplained_share(student, pairs["val_mel"], pairs["val_target"], scale)
        if runtime.contract.closure is not None:
            report["val_closure_agreement"] = closure_agreement(runtime, student, pairs["val_mel"], pairs["val_target"])
    return report


def export_student(student, contract, path: Path) -> float:
    """audio_encoder.onnx from the student (weights rounded to float16 and stored so, as every
    exported graph's are); returns the largest difference between the graph and the module,
    relative to the largest feature (at least 1)."""
    import onnxruntime as ort
    import torch

    from ..contract.graphs import OPSET
    from ..contract.onnx_weights import store_initializers_as_half
    from ..model.rounding import round_parameters_to_half

    round_parameters_to_half(student)
    example = torch.randn(2, contract.audio_window) * 0.1
    with torch.no_grad():
        torch.onnx.export(student, (example,), str(path), dynamo=False, opset_version=OPSET,
                          input_names=["audio"], output_names=["audio_features"],
                          dynamic_axes={"audio": {0: "batch"}, "audio_features": {0: "batch"}},
                          do_constant_folding=True)
        store_initializers_as_half(path)
        expected = student(example).numpy()
    got = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, {"audio": example.numpy()})[0]
    return float(np.abs(got - expected).max() / max(1.0, float(np.abs(expected).max())))


def run(args) -> int:
    from ..contract.retrofit import at_current_schema, corpora_of, credit_corpora, rewrite_model_folder
    from ..contract.runtimes import OnnxRuntime
    from ..cores import passive_omp_wait
    from ..datasets import open_dataset
    from ..datasets.mixture import open_mixture

    passive_omp_wait()
    import torch

    torch.set_num_threads(args.threads)
    src, out, work = Path(args.model), Path(args.out), Path(args.work)
    if src.resolve() == out.resolve():
        raise SystemExit(f"distill-encoder: --out {out} is the model folder itself; write the new model elsewhere")
    dilations = parse_dilations(args.dilations)
    runtime = OnnxRuntime(src, threads=args.threads)
    if args.closure_weight and runtime.contract.closure is None:
        raise SystemExit(f"distill-encoder: --closure-weight: {src} has no closure detector to weigh rows by; "
                         "leave it at 0 or give the model closure guidance first (closure-probe)")
    if args.closure_weight < 0:
        raise SystemExit(f"distill-encoder: --closure-weight {args.closure_weight:g}: give 0 or more")
    ds = open_mixture(args.data, args.data_mix) if args.data_mix else open_dataset(args.data)
    if ds.template.shape != runtime.template.shape or not np.allclose(ds.template, runtime.template, atol=1e-6):
        raise SystemExit(f"distill-encoder: {args.data} animates another head than {src}'s template")
    work.mkdir(parents=True, exist_ok=True)
    teacher = runtime.manifest["files"][GRAPH_FILE]
    draws = {"teacher": teacher, "data": args.data, "data_mix": args.data_mix, "windows": args.windows,
             "val_windows": args.val_windows, "silence_pad": args.silence_pad, "augment": args.augment, "seed": args.seed}
    settings = {**draws, "minutes": None if args.steps else args.minutes, "steps": args.steps or None,
                "batch": args.batch, "lr": args.lr, "channels": args.channels, "dilations": list(dilations),
                "closure_weight": args.closure_weight}
    student = make_student(runtime, args.channels, dilations, args.seed)
    t0 = time.time()
    pairs = cached_pairs(args, runtime, student, ds, draws, work)
    report = train_student(student, pairs, args, settings, work, runtime)
    info = {**settings, "teacher": f"{src.name}/{GRAPH_FILE} (sha256 {teacher})",
            "parameters": sum(p.numel() for p in student.parameters()), **report,
            "seconds": round(time.time() - t0, 1)}
    print("student:", json.dumps(info, indent=1))

    def change(tmp: Path) -> dict:
        diff = export_student(student, runtime.contract, tmp / GRAPH_FILE)
        if diff > 1e-4:
            raise SystemExit(f"distill-encoder: the exported {GRAPH_FILE} differs from the student by {diff:.2g}")
        corpora = ", ".join(corpora_of(args.data, args.data_mix))
        with open(tmp / "NOTICE", "a") as f:  # the student holds none of the teacher's weights, but learned its outputs
            f.write(f"\n{GRAPH_FILE} is a small convolutional encoder trained to reproduce the features of the "
                    f"model's previous audio encoder (credited above), on windows of {corpora}.\n")
        credit_corpora(tmp, f"{GRAPH_FILE} was trained on", args.data, args.data_mix)
        m = at_current_schema(runtime.manifest, runtime.contract)
        m["config"] = {**m["config"], "audio_encoder": "scratch", "audio_channels": args.channels,
                       "audio_dilations": list(dilations)}
        m["training"] = {**(m.get("training") or {}), "audio_encoder_distillation": info}
        return m

    rewrite_model_folder(src, out, change, args.threads, changed_graphs=("audio_encoder",))
    print(f"wrote {out} (audio encoder: the student, {info['parameters']} parameters)")
    return 0
