"""`facepolicy template`: extract the template head asset from a glTF head with ARKit targets."""
from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--glb", default=None, help="glTF/GLB head with ARKit-named morph targets (default: the Face Cap head shipped in openfacefx)")
    parser.add_argument("--out", default="build/template", help="output folder (default: %(default)s)")


def run(args: argparse.Namespace) -> int:
    import sys

    from . import build_template, default_glb
    from .gltf import GltfError

    glb = args.glb or default_glb()
    try:
        t = build_template(glb, args.out)
    except (GltfError, ValueError, FileNotFoundError) as exc:
        print(f"facepolicy template: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {t.path}: head {len(t.neutral)} vertices, {len(t.faces)} triangles, {len(t.morph_names)} ARKit targets, "
          f"lip {len(t.lip)} / upper face {len(t.upper_face)} vertices"
          + (f", capture clip {len(t.capture_weights)} frames at {t.capture_fps:g} fps" if t.capture_weights is not None else ""))
    return 0
