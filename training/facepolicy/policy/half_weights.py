"""Store large weights as float16 in the ONNX files, compute in float32.

The shipped model has to fit the browser's download budget, and most of its bytes are the
8082-channel projections at the ends of the denoiser. Halving the storage of those weights is
lossless with respect to the exported contract when the PyTorch model is rounded the same way
first: `round_parameters_to_half` makes every large parameter exactly representable in float16,
and `store_initializers_as_half` then rewrites the graph to keep those initializers as float16
with a Cast back to float32 in front of their consumers. onnxruntime folds the Cast when it loads
the session, so inference runs on the same float32 values PyTorch used.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

# Below this many elements the saving is not worth a Cast node.
MIN_ELEMENTS = 4096


def round_parameters_to_half(module, min_elements: int = MIN_ELEMENTS, keep=None) -> int:
    """Round every floating parameter with at least `min_elements` values to the nearest float16
    (in place, kept as float32), except those of the submodule `keep` (stored another way).
    Returns how many parameters were rounded."""
    import torch

    kept = {id(p) for p in keep.parameters()} if keep is not None else set()
    count = 0
    with torch.no_grad():
        for p in module.parameters():
            if p.dtype == torch.float32 and p.numel() >= min_elements and id(p) not in kept:
                p.copy_(p.half().float())
                count += 1
    return count


def rewrite_initializers(path: str | Path, convert) -> int:
    """Rewrite the ONNX file at `path`, offering every initializer to `convert(init)`, which returns
    None to keep it or (new initializers, nodes) where the nodes compute a tensor of the old
    initializer's name from the new ones. Checked, then saved through a temporary file. Returns
    how many initializers were replaced."""
    import onnx

    path = Path(path)
    model = onnx.load(str(path))
    graph = model.graph
    kept, producers, replaced = [], [], 0
    for init in graph.initializer:
        conversion = convert(init)
        if conversion is None:
            kept.append(init)
        else:
            kept += conversion[0]
            producers += conversion[1]
            replaced += 1
    del graph.initializer[:]
    graph.initializer.extend(kept)
    # The new producers first, so that the node list stays topologically sorted.
    nodes = list(graph.node)
    del graph.node[:]
    graph.node.extend(producers + nodes)
    onnx.checker.check_model(model)
    tmp = path.with_name(path.name + ".tmp")
    onnx.save(model, str(tmp))
    tmp.replace(path)
    return replaced


def store_initializers_as_half(path: str | Path, min_elements: int = MIN_ELEMENTS) -> int:
    """Rewrite the ONNX file at `path` so that float32 initializers with at least `min_elements`
    values are stored as float16, provided float16 holds them exactly; any other initializer is
    left as it is, so the graph computes the same numbers. Returns how many were converted."""
    import onnx
    from onnx import helper, numpy_helper

    def convert(init):
        if init.data_type != onnx.TensorProto.FLOAT:
            return None
        values = numpy_helper.to_array(init)
        if values.size < min_elements:
            return None
        half = values.astype(np.float16)
        if not np.array_equal(half.astype(np.float32), values):
            # Buffers that were never rounded (the log-mel DFT basis), tensors the exporter folded
            # and int8-grid weights stay float32: converting them would change the graph's numbers.
            return None
        half_name = init.name + "__f16"
        cast = helper.make_node("Cast", [half_name], [init.name], to=onnx.TensorProto.FLOAT, name=init.name + "__cast")
        return [numpy_helper.from_array(half, half_name)], [cast]

    return rewrite_initializers(path, convert)
