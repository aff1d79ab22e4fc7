"""Training the aligner's frame classifier on a corpus with exact phone timings.

The loop runs for a budget of training minutes (summed over resumed runs), draws augmented
examples (datasets.augment: speed, room, band limit, noise, gain; silence padding), and writes a
checkpoint every `ckpt_every` steps and at the end. Run again with the same --out to resume."""
from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from .classes import CLASSES, N_CLASSES
from .data import IGNORE, Utterance, draw_example, make_batch, read_corpus
from .model import FrameClassifier, ModelConfig


@dataclass
class TrainConfig:
    data: str = "data/corpus-default"
    out: str = "data/aligner/aligner.pt"
    minutes: float = 18.0
    batch_size: int = 16
    max_s: float = 6.0
    lr: float = 2e-3
    weight_decay: float = 1e-2
    warmup: int = 100
    label_smoothing: float = 0.05
    seed: int = 0
    threads: int = 1
    log_every: int = 25
    ckpt_every: int = 200
    val_utterances: int = 120
    max_steps: int | None = None  # stop here even if minutes remain (tests)
    model: dict = field(default_factory=lambda: ModelConfig().to_dict())


def save_checkpoint(path: Path, model: FrameClassifier, opt, step: int, elapsed: float, counts: np.ndarray,
                    config: TrainConfig, history: list[dict], extra: dict | None = None) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    prior = (counts + 1.0) / (counts + 1.0).sum()
    state = {"format": "facepolicy-aligner", "classes": CLASSES, "model_config": model.config.to_dict(),
             "model": model.state_dict(), "optimizer": opt.state_dict() if opt is not None else None, "step": step,
             "elapsed_s": elapsed, "class_counts": counts.tolist(), "log_prior": np.log(prior).tolist(),
             "train_config": asdict(config), "history": history, **(extra or {})}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)  # a reader (or a killed run) never sees half a checkpoint


def frame_accuracy(model: FrameClassifier, utts: list[Utterance], batch: int = 16) -> float:
    model.eval()
    right = total = 0
    with torch.no_grad():
        for i in range(0, len(utts), batch):
            ex = [(u.samples(), u.phones) for u in utts[i:i + batch]]
            audio, lengths, labels = make_batch(ex, model.config.hop)
            pred = model(torch.from_numpy(audio), torch.from_numpy(lengths)).argmax(-1).numpy()
            keep = labels != IGNORE
            right += int((pred[keep] == labels[keep]).sum())
            total += int(keep.sum())
    model.train()
    return right / max(total, 1)


def lr_at(config: TrainConfig, step: int, progress: float) -> float:
    warm = min(1.0, (step + 1) / config.warmup)
    return config.lr * warm * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(progress, 1.0))))


def train(config: TrainConfig, train_utts: list[Utterance] | None = None, val_utts: list[Utterance] | None = None,
          init: str | None = None, weights: np.ndarray | None = None, log=print) -> dict:
    """Train (or resume) into config.out; returns the final checkpoint's summary. `init` starts
    the weights from another checkpoint (fine-tuning) when config.out does not exist yet;
    `weights` are sampling probabilities over train_utts (default uniform)."""
    torch.set_num_threads(config.threads)
    out = Path(config.out)
    torch.manual_seed(config.seed)
    model = FrameClassifier(ModelConfig(**config.model))
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    step, elapsed, counts, history = 0, 0.0, np.zeros(N_CLASSES), []
    if out.exists():
        ck = torch.load(out, map_location="cpu", weights_only=True)
        if ck["model_config"] != model.config.to_dict():
            raise SystemExit(f"{out} was trained with another model config ({ck['model_config']}); use another --out")
        model.load_state_dict(ck["model"])
        if ck.get("optimizer"):
            opt.load_state_dict(ck["optimizer"])
        step, elapsed = int(ck["step"]), float(ck["elapsed_s"])
        counts, history = np.array(ck["class_counts"], float), list(ck.get("history", []))
        log(f"aligner: resuming {out} at step {step} ({elapsed / 60:.1f} of {config.minutes:g} min)")
    elif init:
        ck = torch.load(init, map_location="cpu", weights_only=True)
        model.load_state_dict(ck["model"])
        counts = np.array(ck["class_counts"], float)
        log(f"aligner: fine-tuning from {init}")
    if train_utts is None:
        t0 = time.time()
        train_utts = read_corpus(config.data, "train")
        val_utts = read_corpus(config.data, "val")
        log(f"aligner: read {len(train_utts)} train and {len(val_utts)} val utterances in {time.time() - t0:.0f} s")
    val_utts = (val_utts or [])[: config.val_utterances]
    budget = config.minutes * 60
    model.train()
    running, seen = 0.0, 0
    last_ckpt = step
    while elapsed < budget and (config.max_steps is None or step < config.max_steps):
        t_step = time.time()
        rng = np.random.default_rng([config.seed, step])  # a resumed run draws what an unbroken one would
        picks = (rng.integers(0, len(train_utts), config.batch_size) if weights is None
                 else rng.choice(len(train_utts), config.batch_size, p=weights))
        ex = [draw_example(train_utts[i], rng, max_s=config.max_s) for i in picks]
        audio, lengths, labels = make_batch(ex, model.config.hop, rng)
        keep = labels[labels != IGNORE]
        counts += np.bincount(keep, minlength=N_CLASSES)
        for g in opt.param_groups:
            g["lr"] = lr_at(config, step, elapsed / budget)
        logits = model(torch.from_numpy(audio), torch.from_numpy(lengths))
        loss = torch.nn.functional.cross_entropy(logits.reshape(-1, N_CLASSES), torch.from_numpy(labels).reshape(-1),
                                                 ignore_index=IGNORE, label_smoothing=config.label_smoothing)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"aligner: non-finite loss at step {step}; the last checkpoint is kept")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        step += 1
        elapsed += time.time() - t_step
        running += loss.item()
        seen += 1
        if step % config.log_every == 0:
            row = {"step": step, "minutes": round(elapsed / 60, 2), "loss": round(running / seen, 4),
                   "lr": round(opt.param_groups[0]["lr"], 6)}
            running, seen = 0.0, 0
            log(json.dumps(row))
            sys.stdout.flush()
        if step - last_ckpt >= config.ckpt_every or elapsed >= budget or step == config.max_steps:
            row = {"step": step, "minutes": round(elapsed / 60, 2)}
            if val_utts:
                row["val_frame_accuracy"] = round(frame_accuracy(model, val_utts), 4)
            history.append(row)
            log(json.dumps({"checkpoint": str(out), **row}))
            save_checkpoint(out, model, opt, step, elapsed, counts, config, history)
            last_ckpt = step
    if step != last_ckpt or not out.exists():
        save_checkpoint(out, model, opt, step, elapsed, counts, config, history)
    return {"step": step, "minutes": elapsed / 60, "history": history, "checkpoint": str(out)}
