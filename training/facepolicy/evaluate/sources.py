"""What a model to evaluate can be: an exported folder (its ONNX graphs on onnxruntime, read
through the manifest) or a training checkpoint (the PyTorch model, EMA weights). Both run through
the same reference streaming loop."""
from __future__ import annotations

from pathlib import Path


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
