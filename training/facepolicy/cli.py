"""The `facepolicy` command. Each subcommand lives with the code it drives and is imported
lazily, so `facepolicy corpus` does not pay for importing torch."""
from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help). Each module defines add_arguments(parser) and run(args) -> int.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "template": ("facepolicy.template.cli", "extract the template head asset from a glTF head with ARKit morph targets"),
    "corpus": ("facepolicy.corpus.cli", "generate the synthetic talking-face corpus"),
    "train": ("facepolicy.training.train", "train a 3DFacePolicy model"),
    "eval": ("facepolicy.evaluate.evaluate", "evaluate a checkpoint or exported model on a test split"),
    "export": ("facepolicy.contract.export", "export a checkpoint to an ONNX model folder with manifest and golden vectors"),
    "articulate": ("facepolicy.contract.articulate", "give an exported model an articulation gain: the mouth's large motions scaled up on the emitted frames"),
    "closure-probe": ("facepolicy.training.closure_probe", "give an exported model closure guidance: a probe on its audio features learns where the lips seal (/p b m/)"),
    "distill-encoder": ("facepolicy.training.distill_encoder", "give an exported model a small convolutional audio encoder trained to give its audio encoder's features"),
    "quantize": ("facepolicy.contract.quantize", "store an exported model's perception and denoiser weights as int8 (rounded per output channel; computed in float32)"),
    "animate": ("facepolicy.contract.animate", "animate an audio file with an exported model"),
    "realvoice": ("facepolicy.evaluate.real_voice", "check lip sync on real recorded voices (words, or a corpus's held-out speakers per language): closures, opening, rest"),
    "realspeech": ("facepolicy.realspeech.cli", "fetch and convert real recorded speech (Debian packages), align it, build a corpus of it"),
    "report": ("facepolicy.report.cli", "train and evaluate the quality report's variants; write reports/quality.md"),
    "aligner": ("facepolicy.aligner.cli", "train and check the phone aligner for any language (synthetic corpus, then real speech)"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="facepolicy", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    modules = {}
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        module = importlib.import_module(module_name)
        modules[name] = module
        module.add_arguments(sub.add_parser(name, help=help_text, description=help_text))
    args = parser.parse_args(argv)
    return int(modules[args.command].run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
