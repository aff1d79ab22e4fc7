"""Store the Whisper encoder's weights as int8 in the ONNX file, compute in float32.

Whisper tiny.en's encoder is 7.6 M weights: 15 MB even as float16, half the model folder's
budget. Like half_weights, this is exact with respect to the exported contract because the
PyTorch model is rounded first: `round_weights_to_int8` puts every large weight matrix of a module
on a symmetric per-output-channel int8 grid (w = q * s, |q| <= 127), so PyTorch, the golden
vectors and onnxruntime all compute with the same values. `store_initializers_as_int8` then finds
those initializers in the graph and stores q as int8, rebuilt in the graph by a Cast and a Mul by
the per-channel scales (constants the runtime folds when it loads the graph). Only weights are quantised; activations stay float32, so nothing about the runtime's
arithmetic changes.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .half_weights import MIN_ELEMENTS, rewrite_initializers

LEVELS = 127  # symmetric: -127..127, zero point 0


def int8_weights(module, min_elements: int = MIN_ELEMENTS) -> list:
    """The parameters int8 storage applies to: float32 weights with two or more dimensions and at
    least `min_elements` values (biases and norms stay as they are)."""
    import torch

    return [p for p in module.parameters() if p.dtype == torch.float32 and p.dim() >= 2 and p.numel() >= min_elements]


def round_weights_to_int8(module, min_elements: int = MIN_ELEMENTS) -> int:
    """Put every weight of `int8_weights(module)` on the int8 grid of its output channels (dim 0),
    in place. Returns how many were rounded."""
    import torch

    count = 0
    with torch.no_grad():
        for p in int8_weights(module, min_elements):
            peak = p.abs().amax(dim=tuple(range(1, p.dim())), keepdim=True)
            scale = torch.where(peak > 0, peak / LEVELS, torch.ones_like(peak))
            p.copy_(torch.round(p / scale).clamp(-LEVELS, LEVELS) * scale)
            count += 1
    return count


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


def store_initializers_as_int8(path: str | Path, min_elements: int = MIN_ELEMENTS) -> int:
    """Rewrite the ONNX file at `path` so that float32 initializers of at least `min_elements`
    values that lie on a per-channel int8 grid (of their first or last axis: the exporter may have
    transposed a Linear's weight) are stored as int8 and dequantised in the graph. Any other
    initializer is left as it is. Returns how many were converted."""
    import onnx
    from onnx import helper, numpy_helper

    def convert(init):
        if init.data_type != onnx.TensorProto.FLOAT or len(init.dims) < 2 or np.prod(init.dims) < min_elements:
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
                names = [init.name + "__q", init.name + "__scale", init.name + "__float"]
                tensors = [numpy_helper.from_array(q, names[0]), numpy_helper.from_array(scale, names[1])]
                nodes = [helper.make_node("Cast", [names[0]], [names[2]], to=onnx.TensorProto.FLOAT, name=init.name + "__cast"),
                         helper.make_node("Mul", [names[2], names[1]], [init.name], name=init.name + "__dequantize")]
                return tensors, nodes
        return None

    return rewrite_initializers(path, convert)
