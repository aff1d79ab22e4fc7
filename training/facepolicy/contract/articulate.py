"""`facepolicy articulate`: an articulation gain (docs/model-contract.md 6b) for a model folder
that is already exported: the mouth weights of its template, the gain and dead zone in the
manifest, and a golden run that includes them (retrofit.py). The model's graphs are not changed."""
from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="exported model folder")
    p.add_argument("--out", required=True, help="model folder to write (the model with the gain)")
    p.add_argument("--articulation", type=float, nargs=2, metavar=("GAIN", "DEAD_ZONE_MM"), required=True,
                   help="scale the mouth's displacements beyond DEAD_ZONE_MM millimetres from the template by GAIN")
    p.add_argument("--chosen", default="set by facepolicy articulate",
                   help="how GAIN and DEAD_ZONE_MM were chosen, in words (written to the manifest)")
    p.add_argument("--threads", type=int, default=1)


def run(args) -> int:
    from . import articulation as AR
    from .export import articulation_setting
    from .retrofit import at_current_schema, rewrite_model_folder
    from .runtimes import OnnxRuntime
    from ..template import load_template

    a = articulation_setting(args.articulation, "articulate")
    src, out = Path(args.model), Path(args.out)
    if src.resolve() == out.resolve():
        raise SystemExit(f"articulate: --out {out} is the model folder itself; write the new model elsewhere")
    runtime = OnnxRuntime(src, threads=args.threads)
    if runtime.contract.articulation is not None:
        raise SystemExit(f"articulate: {src} already has an articulation gain "
                         f"({runtime.contract.articulation.gain:g}); start from a folder without one")

    def change(tmp: Path) -> dict:
        AR.write_weights(tmp / AR.WEIGHTS_FILE, AR.mouth_weights(load_template(tmp / runtime.manifest["template"]["file"])))
        m = at_current_schema(runtime.manifest, runtime.contract)
        m["articulation"] = AR.manifest_block(a, runtime.contract.vertex_count, args.chosen)
        return m

    rewrite_model_folder(src, out, change, args.threads)
    print(f"wrote {out} (articulation gain {a.gain:g} beyond {a.dead_zone * 1e3:g} mm)")
    return 0
