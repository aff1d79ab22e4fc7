"""Large weights stored compactly in the ONNX files, computed in float32 (docs/model-contract.md §1).
The PyTorch model is rounded first (model/rounding.py), so this is lossless: float16-exact
initializers become float16 plus a Cast, int8-grid ones int8 plus a Cast and a Mul by the scales;
onnxruntime folds these constants at load time, so inference runs on PyTorch's float32 values."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..model.rounding import LEVELS, MIN_ELEMENTS


def rewrite_initializers(path: str | Path, convert) -> int:
    """Rewrite the ONNX file at `path`, offering every initializer to `convert(init)`: None keeps it,
    (new initializers, nodes) replaces it by nodes that compute its name from the new ones.
    Returns how many were replaced."""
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
    """Store the float32 initializers of at least `min_elements` values that float16 holds exactly
    as float16 (the graph computes the same numbers). Returns how many were converted."""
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


def int8_grid(values: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(q, scale) when `values` lies on a symmetric per-`axis` int8 grid, to float32 rounding;
    scale has `values`' rank, with size 1 on every other axis (it broadcasts against q)."""
    others = tuple(d for d in range(values.ndim) if d != axis)
    peak = np.abs(values).max(axis=others, keepdims=True)
    scale = np.where(peak > 0, peak / np.float32(LEVELS), np.float32(1)).astype(np.float32)
    q = np.rint(values / scale)
    if np.abs(q).max() > LEVELS:
        return None
    # A weight rounded by round_weights_to_int8 is q * s; recomputing s from the stored peak can
    # move it by an ulp, so the products agree to float32 rounding, not bit for bit.
    if np.abs(q.astype(np.float32) * scale - values).max() > 4e-7 * max(float(peak.max()), 1e-30):
        return None
    return q.astype(np.int8), scale


def store_initializers_as_int8(path: str | Path, min_elements: int = MIN_ELEMENTS, names: set[str] | None = None) -> int:
    """Store the float32 initializers of at least `min_elements` values (of `names` only, when
    given) that lie on a per-channel int8 grid (of their first or last axis: the exporter may have
    transposed a Linear's weight) as int8, dequantised in the graph. Returns how many were converted."""
    import onnx
    from onnx import helper, numpy_helper

    def convert(init):
        if init.data_type != onnx.TensorProto.FLOAT or len(init.dims) < 2 or np.prod(init.dims) < min_elements:
            return None
        if names is not None and init.name not in names:
            return None
        values = numpy_helper.to_array(init)
        for axis in dict.fromkeys((values.ndim - 1, 0)):
            grid = int8_grid(values, axis)
            if grid is not None:
                q, scale = grid
                # q * s as Cast and Mul rather than DequantizeLinear: onnxruntime folds these
                # constants at load time, exactly as PyTorch computes them, while it turns a
                # DequantizeLinear before a MatMul into a kernel that also quantises the
                # activations (different numbers, and only on some runtimes).
                parts = [init.name + "__q", init.name + "__scale", init.name + "__float"]
                tensors = [numpy_helper.from_array(q, parts[0]), numpy_helper.from_array(scale, parts[1])]
                nodes = [helper.make_node("Cast", [parts[0]], [parts[2]], to=onnx.TensorProto.FLOAT, name=init.name + "__cast"),
                         helper.make_node("Mul", [parts[2], parts[1]], [init.name], name=init.name + "__dequantize")]
                return tensors, nodes
        return None

    return rewrite_initializers(path, convert)
