"""Checkpoints: config + weights (+ EMA weights, optimiser, progress), written atomically."""
from __future__ import annotations

import os
from pathlib import Path

import torch

from .config import ModelConfig
from .face_policy import FacePolicy


class CheckpointError(ValueError):
    """A checkpoint cannot be used here; the message says why and what to do."""


def save_checkpoint(path: str | Path, state: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    torch.save(state, tmp)
    os.replace(tmp, path)


def read_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(state, dict) or "config" not in state or "model" not in state:
        raise CheckpointError(f"{path}: not a facepolicy checkpoint (no 'config'/'model' entries)")
    return state


def check_config(path: str | Path, stored: ModelConfig, expected: ModelConfig) -> None:
    diffs = stored.mismatches(expected)
    if diffs:
        raise CheckpointError(
            f"{path}: checkpoint was made with a different model config ({'; '.join(diffs)}); "
            "train from scratch in a new run folder, or pass the checkpoint's own config")


def load_model(path: str | Path, use_ema: bool = True, expected: ModelConfig | None = None) -> FacePolicy:
    """A model from a checkpoint, its EMA weights by default (what gets exported)."""
    state = read_checkpoint(path)
    cfg = ModelConfig.from_dict(state["config"])
    if expected is not None:
        check_config(path, cfg, expected)
    model = FacePolicy(cfg, torch.zeros(cfg.vertex_count, 3))
    weights = state.get("ema") if use_ema and state.get("ema") is not None else state["model"]
    missing, unexpected = model.load_state_dict(weights, strict=False)
    if missing or unexpected:
        raise CheckpointError(f"{path}: weights do not fit the model (missing {missing[:5]}, unexpected {unexpected[:5]})")
    return model.eval()
