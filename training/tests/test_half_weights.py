"""Large weights are stored as float16 without changing what the graph computes."""
import numpy as np
import onnx
import onnxruntime as ort
import pytest

torch = pytest.importorskip("torch")

from facepolicy.contract.onnx_weights import store_initializers_as_half
from facepolicy.model.rounding import round_parameters_to_half  # noqa: E402


def _export(module, path, x):
    with torch.no_grad():
        torch.onnx.export(module, (x,), str(path), dynamo=False, opset_version=17,
                          input_names=["x"], output_names=["y"])


def test_rounded_weights_are_stored_as_half_and_compute_the_same(tmp_path):
    torch.manual_seed(0)
    module = torch.nn.Sequential(torch.nn.Linear(256, 128), torch.nn.Mish(), torch.nn.Linear(128, 64)).eval()
    assert round_parameters_to_half(module) == 2  # the two weight matrices; biases are too small
    x = torch.randn(4, 256)
    path = tmp_path / "m.onnx"
    _export(module, path, x)
    size_fp32 = path.stat().st_size
    assert store_initializers_as_half(path) == 2
    assert path.stat().st_size < 0.6 * size_fp32
    stored = {i.name: i.data_type for i in onnx.load(str(path)).graph.initializer}
    assert sum(t == onnx.TensorProto.FLOAT16 for t in stored.values()) == 2
    y = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, {"x": x.numpy()})[0]
    np.testing.assert_allclose(y, module(x).detach().numpy(), atol=1e-6)


def test_unrounded_weights_stay_float32(tmp_path):
    torch.manual_seed(0)
    module = torch.nn.Linear(256, 128).eval()
    x = torch.randn(2, 256)
    path = tmp_path / "m.onnx"
    _export(module, path, x)
    assert store_initializers_as_half(path) == 0
    y = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, {"x": x.numpy()})[0]
    np.testing.assert_allclose(y, module(x).detach().numpy(), atol=1e-6)
