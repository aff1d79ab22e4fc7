"""What a model to evaluate can be: an exported folder (its ONNX graphs on onnxruntime, read
through the manifest) or a training checkpoint (the PyTorch model, EMA weights). Both run through
the same reference streaming loop."""
from __future__ import annotations

import copy
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..contract.stream import MODEL_CLOSURE


def add_source_arguments(p) -> None:
    """--model FOLDER | --checkpoint FILE, one of them required (argparse)."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--model", help="exported model folder (its ONNX graphs on onnxruntime)")
    src.add_argument("--checkpoint", help="training checkpoint (the PyTorch model, EMA weights)")


def add_loop_arguments(p) -> None:
    """The loop's settings (argparse; default: the model's own): --closure-guidance FROM TO |
    --no-closure-guidance, and --articulation-gain G."""
    p.add_argument("--articulation-gain", type=float, default=None, metavar="G",
                   help="scale the mouth's large motions by G on the emitted frames (docs/model-contract.md 6b); "
                        "1: off (default: the model's own gain; a model without one gets the template's mouth "
                        "weights and a 1 mm dead zone)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--closure-guidance", type=float, nargs=2, metavar=("FROM", "TO"), default=None,
                   help="pull the lips shut where the viseme head's /p b m/ probability p is high: strength "
                        "clamp((p - FROM) / (TO - FROM), 0, 1) (default: the model's own setting)")
    g.add_argument("--no-closure-guidance", action="store_true", help="run without closure guidance")


def closure_choice(args):
    """The loop's closure setting from add_loop_arguments' flags: MODEL_CLOSURE, None or a range."""
    from ..contract.closure import ClosureRange

    if getattr(args, "no_closure_guidance", False):
        return None
    if getattr(args, "closure_guidance", None):
        lo, hi = args.closure_guidance
        try:
            return ClosureRange(lo, hi)
        except ValueError as exc:
            raise SystemExit(f"--closure-guidance {lo:g} {hi:g}: {exc}") from exc
    return MODEL_CLOSURE


def articulation_choice(args) -> float | None:
    """--articulation-gain's value (None: the model's own), checked."""
    from ..contract.articulation import Articulation

    gain = getattr(args, "articulation_gain", None)
    if gain is not None:
        try:
            Articulation(gain, 0.0)
        except ValueError as exc:
            raise SystemExit(f"--articulation-gain {gain:g}: {exc}") from exc
    return gain


def with_articulation(runtime, asset, gain: float | None):
    """`runtime` with articulation gain `gain` (None: as the model has it; 1: off). A model without
    a gain of its own gets `asset`'s mouth weights and the default dead zone."""
    from ..contract import articulation as AR

    if gain is None:
        return runtime
    out = copy.copy(runtime)
    own = runtime.contract.articulation
    a = None if gain == 1.0 else AR.Articulation(gain, own.dead_zone if own else AR.DEFAULT_DEAD_ZONE)
    out.contract = replace(runtime.contract, articulation=a)
    if a is not None and getattr(runtime, "articulation_weights", None) is None:
        out.articulation_weights = AR.mouth_weights(asset)
    return out


def with_closure(runtime, asset, closure):
    """`runtime` with closure guidance set (closure_choice's value): a checkpoint gets the
    sealed-lips pose of `asset`; an exported model must carry its own detector and pose."""
    if closure == MODEL_CLOSURE:
        return runtime
    from ..contract.closure import sealed_lips_pose
    from .conditions import RealVoiceError

    out = copy.copy(runtime)
    out.contract = replace(runtime.contract, closure=closure)
    if closure is not None and getattr(runtime, "closure_pose", None) is None:
        if not hasattr(runtime, "model"):
            raise RealVoiceError(f"{runtime.folder}: this model has no closure detector; re-export it with "
                                 "--closure-guidance FROM TO")
        out.closure_pose = sealed_lips_pose(asset)
    return out


def loop_of(runtime) -> dict:
    """The loop settings a runtime runs with, for result files: closure guidance [from, to] and
    articulation [gain, dead zone in metres], each None when off."""
    c, a = runtime.contract.closure, runtime.contract.articulation
    return {"closure_guidance": None if c is None else [c.lo, c.hi],
            "articulation": None if a is None else [a.gain, a.dead_zone]}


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


def open_policy_on_head(source: str | Path, template: str | Path | None, threads: int, closure=MODEL_CLOSURE,
                        articulation_gain: float | None = None):
    """(runtime, template asset, kind) for an exported model folder or a training checkpoint,
    with closure guidance as `closure` (closure_choice) says and the articulation gain as
    `articulation_gain` (articulation_choice) does."""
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
    return with_articulation(with_closure(runtime, asset, closure), asset, articulation_gain), asset, kind
