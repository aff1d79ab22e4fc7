"""`facepolicy quantize`: the perception's and the denoiser's large weights rounded to int8 grids,
one scale per output channel, and stored as int8 (as export stores the Whisper encoder's): the
two graphs shrink to about half their float16 size. Weight-only: the graphs still compute in
float32, on the rounded weights, so every runtime computes the same numbers from them, and the
golden run is made again through them. The rounding changes the model a little; measure it
(`realvoice`, `eval`) before shipping it."""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

GRAPHS = ("perception", "denoiser")
HALF_SUFFIX = "__f16"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="exported model folder")
    p.add_argument("--out", required=True, help="model folder to write (the model with int8-stored weights)")
    p.add_argument("--threads", type=int, default=1)


def output_axis(op: str, node, rank: int) -> int | None:
    """The axis of a weight's output channels, for the weight input of `node`; None for another use."""
    if op == "Conv":
        return 0  # (out, in, k)
    if op == "MatMul" and rank == 2:
        return 1  # x @ W: W is (in, out)
    if op == "Gemm" and rank == 2:
        trans_b = next((a.i for a in node.attribute if a.name == "transB"), 0)
        return 0 if trans_b else 1
    return None


def round_weights_of_graph(path: Path) -> set[str]:
    """Puts the graph's float16-stored matrix and convolution weights on per-output-channel int8
    grids, as float32 initializers (store_initializers_as_int8 then stores them as int8).
    Returns the names of the rounded weights."""
    import onnx
    from onnx import numpy_helper

    from ..model.rounding import LEVELS, MIN_ELEMENTS

    model = onnx.load(str(path))
    graph = model.graph
    halves = {i.name: i for i in graph.initializer if i.name.endswith(HALF_SUFFIX)}
    casts = {n.output[0]: n for n in graph.node if n.op_type == "Cast" and n.input[0] in halves}
    rounded = []
    for node in graph.node:
        if len(node.input) < 2 or node.input[1] not in casts:
            continue
        cast = casts[node.input[1]]
        values = numpy_helper.to_array(halves[cast.input[0]]).astype(np.float32)
        axis = output_axis(node.op_type, node, values.ndim)
        if axis is None or values.size < MIN_ELEMENTS or cast in rounded:
            continue
        others = tuple(d for d in range(values.ndim) if d != axis)
        peak = np.abs(values).max(axis=others, keepdims=True)
        scale = np.where(peak > 0, peak / np.float32(LEVELS), np.float32(1)).astype(np.float32)
        grid = (np.clip(np.rint(values / scale), -LEVELS, LEVELS) * scale).astype(np.float32)
        graph.initializer.remove(halves[cast.input[0]])
        graph.initializer.append(numpy_helper.from_array(grid, cast.output[0]))
        rounded.append(cast)
    for cast in rounded:
        graph.node.remove(cast)
    onnx.save(model, str(path))
    return {cast.output[0] for cast in rounded}


def run(args) -> int:
    from .onnx_weights import store_initializers_as_int8
    from .retrofit import at_current_schema, rewrite_model_folder
    from .runtimes import OnnxRuntime

    src, out = Path(args.model), Path(args.out)
    if src.resolve() == out.resolve():
        raise SystemExit(f"quantize: --out {out} is the model folder itself; write the new model elsewhere")
    runtime = OnnxRuntime(src, threads=args.threads)
    done = (runtime.manifest.get("training") or {}).get("int8_weights")
    if done:
        raise SystemExit(f"quantize: {src}'s {', '.join(done)} weights are int8-stored already")

    counts = {}

    def change(tmp: Path) -> dict:
        for name in GRAPHS:
            file = tmp / runtime.manifest["graphs"][name]["file"]
            rounded = round_weights_of_graph(file)
            stored = store_initializers_as_int8(file, names=rounded)
            if stored != len(rounded):  # a rounded weight left in float32 would ship silently large
                raise SystemExit(f"quantize: {file.name}: {len(rounded)} weights rounded, {stored} stored as int8")
            counts[name] = stored
        m = at_current_schema(runtime.manifest, runtime.contract)
        m["training"] = {**(m.get("training") or {}), "int8_weights": counts}
        return m

    rewrite_model_folder(src, out, change, args.threads, changed_graphs=GRAPHS)
    print(f"wrote {out} (weights stored as int8: {', '.join(f'{k} {v}' for k, v in counts.items())})")
    return 0
