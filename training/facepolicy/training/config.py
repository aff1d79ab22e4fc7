"""Every training setting in one typed object: the `facepolicy train` command line, the quality
report and the tests all build a TrainConfig and pass it to training.train.train()."""
from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path


@dataclass
class TrainConfig:
    data: str = field(metadata={"help": "dataset folder (generated corpus, VOCASET or BIWI layout)", "required": True})
    out: str = field(metadata={"help": "run folder for checkpoints and logs, e.g. runs/default", "required": True})
    data_mix: str = field(default="", metadata={
        "help": "more corpora drawn beside --data, each with its share of the drawn training sequences, "
                "e.g. data/corpus-real=0.3 (the --data corpus takes the rest)"})
    # ModelConfig overrides of this run (the CLI reads them from the JSON file --config).
    model: dict = field(default_factory=dict)
    resume: bool = field(default=False, metadata={"help": "continue from <out>/last.pt"})
    init: str = field(default="", metadata={
        "help": "start from this checkpoint's weights (model and EMA, same model config) with a new optimiser "
                "and schedule: a longer run that builds on a finished one"})
    steps: int = field(default=20000, metadata={"help": "planned optimiser steps (the lr schedule spans them)"})
    minutes: float | None = field(default=None, metadata={
        "help": "training-time budget: the lr schedule runs on elapsed training time instead of steps, so a slower "
                "or busier machine trains fewer steps but still finishes on time"})
    batch_size: int = 32
    lr: float = 1e-4
    lr_min: float = 1e-6
    warmup: int = 100
    weight_decay: float = 1e-6
    ema_decay: float = 0.999
    viseme_weight: float = field(default=0.5, metadata={"help": "weight of the auxiliary viseme loss (0 = off)"})
    augment: float = field(default=0.8, metadata={"help": "probability that a drawn sequence is augmented"})
    silence_pad: float = field(default=0.0, metadata={
        "help": "probability that a drawn sequence gets 0.2-1.5 s of silence before and/or after it, the face at "
                "rest there (teaches rest in silence and noise; 0 = off)"})
    state_noise: float = field(default=0.2, metadata={
        "help": "perturb observed states by up to this fraction of another example's offset"})
    pool: int = field(default=96, metadata={"help": "sequences held in memory for drawing windows"})
    refresh: int = field(default=4, metadata={"help": "pool sequences replaced per step"})
    val_every: int = 250
    ckpt_every: int = 250
    log_every: int = 25
    threads: int = field(default=1, metadata={"help": "torch CPU threads (1 leaves a core to the data thread)"})
    stop_after: int | None = field(default=None, metadata={
        "help": "leave after this many steps in this process, checkpointed (continue with --resume)"})
    seed: int = 0
    device: str = field(default="auto", metadata={"help": "auto (cuda when available), cpu or cuda"})

    def to_dict(self) -> dict:
        return asdict(self)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """One flag per TrainConfig field (--batch-size for batch_size), and --config for `model`."""
    p.add_argument("--config", default=None, help="JSON file of model config overrides (see model/config.py)")
    for f in fields(TrainConfig):
        if f.name == "model":
            continue
        flag = "--" + f.name.replace("_", "-")
        kw = {"help": f.metadata.get("help")}
        if f.type == "bool":
            p.add_argument(flag, action="store_true", **kw)
            continue
        kind = {"int": int, "float": float, "str": str, "int | None": int, "float | None": float}[f.type]
        if f.metadata.get("required"):
            p.add_argument(flag, type=kind, required=True, **kw)
        else:
            p.add_argument(flag, type=kind, default=f.default, **kw)


def from_args(args: argparse.Namespace) -> TrainConfig:
    model = json.loads(Path(args.config).read_text()) if args.config else {}
    return TrainConfig(model=model, **{f.name: getattr(args, f.name) for f in fields(TrainConfig) if f.name != "model"})
