"""int8 weight storage: the rounded PyTorch module and the int8-stored ONNX graph compute the same
numbers, only grid weights are converted, and the file shrinks about fourfold."""
import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")

from facepolicy.contract.onnx_weights import store_initializers_as_half  # noqa: E402
from facepolicy.contract.onnx_weights import int8_grid, store_initializers_as_int8
from facepolicy.model.rounding import LEVELS, round_weights_to_int8  # noqa: E402


class Net(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = torch.nn.Conv1d(32, 64, 3, padding=1)
        self.fc1 = torch.nn.Linear(64, 256)
        self.fc2 = torch.nn.Linear(256, 32)

    def forward(self, x):  # (B, 32, T) -> (B, T, 32)
        return self.fc2(torch.nn.functional.gelu(self.fc1(self.conv(x).transpose(1, 2))))


def export(net, path):
    x = torch.randn(2, 32, 10)
    torch.onnx.export(net, (x,), str(path), dynamo=False, opset_version=17, input_names=["x"], output_names=["y"],
                      dynamic_axes={"x": {0: "b"}, "y": {0: "b"}})
    return x


def test_rounding_puts_each_output_channel_on_a_127_level_grid():
    torch.manual_seed(0)
    net = Net()
    before = net.fc1.weight.detach().clone()
    assert round_weights_to_int8(net) == 3  # the biases are 1-D and stay as they are
    w = net.fc1.weight.detach()
    scale = w.abs().amax(dim=1, keepdim=True) / LEVELS
    q = w / scale
    assert torch.allclose(q, q.round(), atol=1e-4) and q.abs().max() <= LEVELS + 1e-4
    assert (w - before).abs().max() <= scale.max() / 2 + 1e-7  # nearest level
    assert int8_grid(w.numpy(), 0) is not None and int8_grid(before.numpy(), 0) is None


def test_int8_stored_graph_matches_the_rounded_module(tmp_path):
    torch.manual_seed(1)
    net = Net().eval()
    round_weights_to_int8(net)
    path = tmp_path / "net.onnx"
    x = export(net, path)
    size = path.stat().st_size
    assert store_initializers_as_int8(path) == 3
    assert store_initializers_as_half(path) == 0  # nothing large is left in float32 to convert
    graph = onnx.load(str(path)).graph
    assert sum(i.data_type == onnx.TensorProto.INT8 and len(i.dims) >= 2 for i in graph.initializer) == 3
    assert sum(n.name.endswith("__dequantize") for n in graph.node) == 3
    assert path.stat().st_size < size / 3
    with torch.no_grad():
        want = net(x).numpy()
    # At every optimisation level: the runtime must not turn the dequantisation into int8 arithmetic.
    for level in (ort.GraphOptimizationLevel.ORT_DISABLE_ALL, ort.GraphOptimizationLevel.ORT_ENABLE_ALL):
        options = ort.SessionOptions()
        options.graph_optimization_level = level
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        np.testing.assert_allclose(session.run(None, {"x": x.numpy()})[0], want, atol=1e-6)


def test_weights_off_the_grid_are_left_in_float(tmp_path):
    torch.manual_seed(2)
    net = Net().eval()
    path = tmp_path / "net.onnx"
    export(net, path)
    assert store_initializers_as_int8(path) == 0
    graph = onnx.load(str(path)).graph
    assert not any(i.data_type == onnx.TensorProto.INT8 for i in graph.initializer)
