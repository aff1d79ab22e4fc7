"""What a model to evaluate can be: an exported folder (its ONNX graphs on onnxruntime, read
through the manifest) or a training checkpoint (the PyTorch model, EMA weights). Both run through
the same reference streaming loop."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def add_source_arguments(p) -> None:
    """--model FOLDER | --checkpoint FILE, one of them required (argparse)."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--model", help="exported model folder (its ONNX graphs on onnxruntime)")
    src.add_argument("--checkpoint", help="training checkpoint (the PyTorch model, EMA weights)")


def open_policy(source: str | Path, threads: int = 1):
    """(runtime, kind): kind 'onnx' for a model folder, 'checkpoint' for a checkpoint file."""
    source = Path(source)
    if source.is_dir():
        from ..contract.runtimes import OnnxRuntime

        return OnnxRuntime(source, threads=threads), "onnx"
    if source.is_file():
        import torch

        from ..contract.runtimes import TorchRuntime
        from ..model.checkpoint import load_model

        torch.set_num_threads(threads)
        return TorchRuntime(load_model(source)), "checkpoint"
    raise FileNotFoundError(f"{source}: neither an exported model folder nor a checkpoint file")


def open_policy_on_head(source: str | Path, template: str | Path | None, threads: int):
    """(runtime, template asset, kind) for an exported model folder or a training checkpoint."""
    from ..template import SHIPPED_TEMPLATE, load_template
    from .conditions import RealVoiceError

    source = Path(source)
    try:
        runtime, kind = open_policy(source, threads)
    except FileNotFoundError as exc:
        raise RealVoiceError(str(exc)) from exc
    if kind == "onnx":
        asset = load_template(template or source / runtime.manifest["template"]["file"])
    else:
        folder = Path(template) if template else SHIPPED_TEMPLATE
        if not (folder / "template.glb").is_file():
            raise RealVoiceError(f"{folder}: no template.glb; pass template= the template or model folder the "
                                 f"checkpoint {source} was trained on")
        asset = load_template(folder)
    if asset.neutral.shape != runtime.template.shape or not np.allclose(asset.neutral, runtime.template, atol=1e-6):
        raise RealVoiceError(f"{source}: its template is not the head in {asset.path}; pass template= the folder "
                             "it was trained on")
    return runtime, asset, kind
