"""The ONNX graphs of a model folder (three, and the closure detector when the model has
guidance): their tensor specs (the manifest's `graphs` block) and their export from the PyTorch
model, large weights stored as float16 (and a Whisper encoder's as int8) by onnx_weights."""
from __future__ import annotations

from pathlib import Path

OPSET = 17


def graph_specs(cfg, closure: bool = False) -> dict:
    """Tensor names, shapes ('batch' = dynamic) and dtypes of the graphs (with `closure`, the fourth)."""
    def tensor(name, *shape, dtype="float32"):
        return {"name": name, "shape": ["batch", *shape], "dtype": dtype}

    features = tensor("audio_features", cfg.horizon, cfg.audio_dim)
    observation = tensor("observation", cfg.horizon, cfg.obs_dim)
    specs = {
        "audio_encoder": {"file": "audio_encoder.onnx", "inputs": [tensor("audio", cfg.audio_window)],
                          "outputs": [features]},
        "perception": {"file": "perception.onnx",
                       "inputs": [tensor("states", cfg.n_obs, cfg.vertex_count, 3), features],
                       "outputs": [observation]},
        "denoiser": {"file": "denoiser.onnx",
                     "inputs": [tensor("noisy_actions", cfg.horizon, cfg.action_channels),
                                tensor("timestep", dtype="int64"), observation],
                     "outputs": [tensor("noise", cfg.horizon, cfg.action_channels)]},
    }
    if closure:
        specs["closure"] = closure_graph_spec(features, cfg.horizon)
    return specs


def closure_graph_spec(features: dict, horizon: int) -> dict:
    """The closure detector's entry in `graphs`: the audio encoder's features in, H probabilities out."""
    return {"file": "closure.onnx", "inputs": [features],
            "outputs": [{"name": "closure", "shape": ["batch", horizon], "dtype": "float32"}]}


def _graph_module(model, method: str):
    """One of the model's three graph methods as the forward of a module (what the exporter traces)."""
    import torch.nn as nn

    class Graph(nn.Module):
        def __init__(self):
            super().__init__()
            self.m = model

        def forward(self, *inputs):
            return getattr(self.m, method)(*inputs)

    return Graph().eval()


def export_graphs(model, folder: Path, int8_audio: bool = False, closure: bool = False) -> None:
    """Writes the graphs (with `closure`, the closure detector too); their large weights are
    stored as float16 (see onnx_weights), which requires the model's parameters to be rounded to
    float16 already (export_model does), and with `int8_audio` the audio encoder's int8-grid
    weights as int8."""
    import torch

    from ..model.rounding import int8_weights
    from .onnx_weights import store_initializers_as_half, store_initializers_as_int8

    cfg = model.cfg
    specs = graph_specs(cfg, closure)
    b = 2  # a batch of 2 keeps the exporter from baking a batch of 1 into the GRU
    examples = {
        "audio_encoder": ("encode_audio", (torch.randn(b, cfg.audio_window) * 0.1,)),
        "perception": ("observe", (model.template.expand(b, cfg.n_obs, -1, -1).contiguous(), torch.randn(b, cfg.horizon, cfg.audio_dim))),
        "denoiser": ("predict_noise", (torch.randn(b, cfg.horizon, cfg.action_channels), torch.tensor([cfg.train_timesteps - 1, 1]), torch.randn(b, cfg.horizon, cfg.obs_dim))),
    }
    if closure:
        examples["closure"] = ("detect_closure", (torch.randn(b, cfg.horizon, cfg.audio_dim),))
    for name, (method, inputs) in examples.items():
        spec = specs[name]
        names_in = [t["name"] for t in spec["inputs"]]
        names_out = [t["name"] for t in spec["outputs"]]
        dyn = {n: {0: "batch"} for n in names_in + names_out}
        with torch.no_grad():
            torch.onnx.export(_graph_module(model, method), inputs, str(folder / spec["file"]), dynamo=False,
                              opset_version=OPSET, input_names=names_in, output_names=names_out, dynamic_axes=dyn,
                              do_constant_folding=True)
        if int8_audio and name == "audio_encoder":
            expected = len(int8_weights(model.audio_encoder.whisper))
            found = store_initializers_as_int8(folder / spec["file"])
            if found != expected:  # a weight off its grid would otherwise ship in float32, silently
                raise ValueError(f"{spec['file']}: {found} of Whisper's {expected} weight matrices lie on an int8 grid; "
                                 "was the model built with whisper_int8 and its checkpoint's weights left as trained?")
        store_initializers_as_half(folder / spec["file"])
