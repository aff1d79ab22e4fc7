"""Round a PyTorch model's weights to the grids its ONNX export stores them on, in place and kept
as float32 (contract/onnx_weights.py stores them): float16 for every large parameter, and a
symmetric per-output-channel int8 grid (w = q * s, |q| <= 127) for the Whisper encoder's weight
matrices. Rounded first, PyTorch, the golden vectors and onnxruntime all compute with the same
values, so the smaller storage is exact with respect to the exported contract."""
from __future__ import annotations

# Below this many elements the saving is not worth a Cast node.
MIN_ELEMENTS = 4096
LEVELS = 127  # int8, symmetric: -127..127, zero point 0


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
