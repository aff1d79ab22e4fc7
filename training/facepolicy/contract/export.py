"""`facepolicy export`: a checkpoint -> an ONNX model folder (the contract with the browser; its
files are listed in docs/model-contract.md §1). The folder is written under a temporary name and
swapped into place, so a failed export never leaves a half-written model behind."""
from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np

from ..files import TRAINING_INFO, replace_folder
from .golden import GOLDEN_STREAM_SECONDS, write_golden
from .graphs import OPSET, export_graphs, graph_specs
from .manifest import build_manifest


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", nargs="?", help="training checkpoint (.pt); omit with --init")
    p.add_argument("--init", action="store_true", help="export a freshly initialised (untrained) model")
    p.add_argument("--template", default=None,
                   help="template folder (template.glb, regions.json; default: the shipped head, models/default)")
    p.add_argument("--out", required=True, help="model folder to write, e.g. models/default")
    p.add_argument("--ddim-steps", type=int, default=None, help="DDIM step count written to the manifest")
    p.add_argument("--initial-noise-scale", type=float, default=None,
                   help="standard deviation of DDIM's starting sample written to the manifest (default 1)")
    p.add_argument("--closure-guidance", type=float, nargs=2, metavar=("FROM", "TO"), default=None,
                   help="ship closure guidance (docs/model-contract.md 6a): the viseme head as a fourth graph, the "
                        "sealed-lips pose, and this strength range on its /p b m/ probability")
    p.add_argument("--articulation", type=float, nargs=2, metavar=("GAIN", "DEAD_ZONE_MM"), default=None,
                   help="ship an articulation gain (docs/model-contract.md 6b): the mouth's displacements beyond "
                        "DEAD_ZONE_MM millimetres from the template scaled by GAIN on the emitted frames")
    p.add_argument("--golden-audio", default=None, help="audio file for the golden streaming run (default: synthetic)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--training-info", default=None,
                   help=f"JSON file of training details for the manifest (default: the {TRAINING_INFO} that "
                        "train wrote beside the checkpoint)")


def run(args) -> int:
    from dataclasses import replace

    import torch

    from ..model.checkpoint import load_model
    from ..model.config import ModelConfig
    from ..model.face_policy import FacePolicy
    from ..template import SHIPPED_TEMPLATE, load_template

    torch.manual_seed(args.seed)
    template = load_template(args.template or SHIPPED_TEMPLATE)
    info_file = Path(args.training_info) if args.training_info else None
    if args.init:
        model = FacePolicy(ModelConfig(vertex_count=len(template.neutral)), template.neutral).eval()
        # A fresh U-Net predicts exactly no motion (zero output layer); small random output
        # weights make the golden vectors of an untrained model exercise the whole loop.
        with torch.no_grad():
            model.denoiser.out_proj.weight.normal_(0, 0.02)
        trained = False
    elif args.checkpoint:
        model = load_model(args.checkpoint)
        if not model.cfg.exportable:
            raise SystemExit(f"{args.checkpoint}: an ablation model (representation {model.cfg.representation!r}, "
                             f"decoder {model.cfg.decoder!r}) that the model contract cannot describe; only "
                             "representation 'action' with decoder 'diffusion' exports (evaluate it with `facepolicy eval`)")
        trained = True
        info_file = info_file or Path(args.checkpoint).with_name(TRAINING_INFO)
    else:
        raise SystemExit("export: give a checkpoint, or --init for an untrained model")
    sampling = {k: getattr(args, k) for k in ("ddim_steps", "initial_noise_scale") if getattr(args, k) is not None}
    model.cfg = replace(model.cfg, **sampling)
    golden_audio = None
    if args.golden_audio:
        from .audio_io import read_audio

        golden_audio = read_audio(args.golden_audio, model.cfg.sample_rate)[: int(GOLDEN_STREAM_SECONDS * model.cfg.sample_rate)]
    if args.training_info and not info_file.is_file():
        raise SystemExit(f"export: {info_file}: no such training-info file")
    info = json.loads(info_file.read_text()) if info_file is not None and info_file.is_file() else None
    closure = None
    if args.closure_guidance:
        from .closure import ClosureRange

        try:
            closure = ClosureRange(*args.closure_guidance)
        except ValueError as exc:
            raise SystemExit(f"export: --closure-guidance: {exc}") from exc
    articulation = articulation_setting(args.articulation, "export") if args.articulation else None
    out = export_model(model, template, args.out, trained=trained, golden_audio=golden_audio,
                       seed=args.seed, training=info, closure=closure, articulation=articulation)
    print(f"exported {out}")
    return 0


def articulation_setting(values, command: str):
    """An articulation.Articulation from a GAIN DEAD_ZONE_MM pair of flags; bad values exit, named."""
    from .articulation import Articulation

    gain, dead_zone_mm = values
    try:
        return Articulation(gain, dead_zone_mm * 1e-3)
    except ValueError as exc:
        raise SystemExit(f"{command}: --articulation {gain:g} {dead_zone_mm:g}: {exc}") from exc


def export_model(model, template, out: str | Path, trained: bool, golden_audio: np.ndarray | None = None,
                 seed: int = 0, training: dict | None = None, closure=None, articulation=None) -> Path:
    """Exports `model` (whose large parameters are rounded to float16 in place, except a Whisper
    encoder's that it was trained with on an int8 grid, `whisper_int8`) to the folder `out`, with
    closure guidance when `closure` (a closure.ClosureRange) is given and an articulation gain
    when `articulation` (an articulation.Articulation) is."""
    from . import articulation as AR
    from .closure import POSE_FILE, sealed_lips_pose, write_pose
    from ..model.rounding import round_parameters_to_half

    out = Path(out)
    if not np.allclose(model.template.numpy(), template.neutral, atol=1e-7):
        raise ValueError(f"{template.path}: this template's neutral mesh is not the one the model was trained on")
    tmp = out.with_name(out.name + ".tmp-export")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        # The head, and the hand-written docs that live beside an existing export (TRAINING.md, config.json).
        for src in [Path(template.path) / n for n in ("template.glb", "regions.json", "NOTICE")] + \
                [out / n for n in ("TRAINING.md", "config.json", "README.md")]:
            if src.is_file():
                shutil.copyfile(src, tmp / src.name)
        if model.cfg.audio_encoder == "whisper":  # its weights come with their own licence notice
            from ..model.whisper import NOTICE

            notice = tmp / "NOTICE"
            # Re-exporting into models/default copies a NOTICE that already carries it.
            if NOTICE.strip() not in (notice.read_text() if notice.is_file() else ""):
                with open(notice, "a") as f:
                    f.write(NOTICE)
        # Rounded once here, so the ONNX files, the golden vectors (PyTorch outputs) and the
        # streaming run all describe the same float16-representable weights.
        int8_audio = model.cfg.audio_encoder == "whisper" and model.cfg.whisper_int8
        # The int8-grid weights stay as trained: float16 rounding would move them off the grid.
        round_parameters_to_half(model, keep=model.audio_encoder.whisper if int8_audio else None)
        export_graphs(model, tmp, int8_audio, closure=closure is not None)
        if closure is not None:
            write_pose(tmp / POSE_FILE, sealed_lips_pose(template))
        block = None
        if articulation is not None:
            AR.write_weights(tmp / AR.WEIGHTS_FILE, AR.mouth_weights(template))
            block = AR.manifest_block(articulation, model.cfg.vertex_count, "set at export (--articulation)")
        golden = write_golden(model, tmp, seed, golden_audio, closure, articulation)
        manifest = build_manifest(model.cfg, graph_specs(model.cfg, closure is not None), template, tmp, trained, golden,
                                  training, OPSET, closure, block)
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
        replace_folder(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
