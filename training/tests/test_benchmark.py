"""FLOP counting of the policy benchmark on graphs whose cost is known by hand."""
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from facepolicy.evaluate.benchmark import graph_flops, matmul_graph


def _model(nodes, inputs, outputs, inits):
    g = helper.make_graph(nodes, "g", inputs, outputs, [numpy_helper.from_array(v, k) for k, v in inits.items()])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    onnx.checker.check_model(m)
    return m


def test_matmul_graph_counts_2mkn(tmp_path):
    path = tmp_path / "mm.onnx"
    path.write_bytes(matmul_graph(4, 6, 5).SerializeToString())
    f = graph_flops(path, {"a": np.ones((4, 6), np.float32)})
    assert f == {"total": 2 * 4 * 6 * 5, "by_op": {"MatMul": 2 * 4 * 6 * 5}}


def test_conv_gemm_gru_and_a_runtime_reshape(tmp_path):
    rng = np.random.default_rng(0)
    f32 = lambda *s: rng.standard_normal(s).astype(np.float32)
    hidden, seq, cin = 5, 7, 3
    inits = {
        "conv_w": f32(8, cin, 3),          # Conv1d 3 -> 8 channels, kernel 3, padding 1
        "gemm_w": f32(8 * seq, 4),         # (1, 56) x (56, 4)
        "gru_w": f32(1, 3 * hidden, 4), "gru_r": f32(1, 3 * hidden, hidden),
        "flat": np.array([1, -1], np.int64),
    }
    nodes = [
        helper.make_node("Conv", ["x", "conv_w"], ["c"], pads=[1, 1]),
        # The Reshape target of the Gemm input is only known at run time.
        helper.make_node("Reshape", ["c", "flat"], ["cf"]),
        helper.make_node("Gemm", ["cf", "gemm_w"], ["g"]),
        helper.make_node("Unsqueeze", ["g", "axes"], ["gs"]),
        helper.make_node("Expand", ["gs", "seqshape"], ["gx"]),  # (seq, 1, 4)
        helper.make_node("GRU", ["gx", "gru_w", "gru_r"], ["y", "h"], hidden_size=hidden),
    ]
    inits["axes"] = np.array([0], np.int64)
    inits["seqshape"] = np.array([seq, 1, 4], np.int64)
    m = _model(nodes, [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, cin, seq])],
               [helper.make_tensor_value_info("h", TensorProto.FLOAT, [1, 1, hidden])], inits)
    path = tmp_path / "g.onnx"
    path.write_bytes(m.SerializeToString())
    f = graph_flops(path, {"x": f32(1, cin, seq)})
    conv = 2 * (8 * seq) * (cin * 3)
    gemm = 2 * 4 * (8 * seq)
    gru = 2 * seq * 1 * 3 * hidden * (4 + hidden)
    assert f["by_op"] == {"Conv": conv, "Gemm": gemm, "GRU": gru}
    assert f["total"] == conv + gemm + gru


def test_einsum_counts_every_index_once(tmp_path):
    m = _model([helper.make_node("Einsum", ["a", "b"], ["y"], equation="bij,bjk->bik")],
               [helper.make_tensor_value_info("a", TensorProto.FLOAT, [2, 3, 4]),
                helper.make_tensor_value_info("b", TensorProto.FLOAT, [2, 4, 5])],
               [helper.make_tensor_value_info("y", TensorProto.FLOAT, [2, 3, 5])], {})
    path = tmp_path / "e.onnx"
    path.write_bytes(m.SerializeToString())
    f = graph_flops(path, {"a": np.ones((2, 3, 4), np.float32), "b": np.ones((2, 4, 5), np.float32)})
    assert f["total"] == 2 * 2 * 3 * 4 * 5


def test_missing_feed_is_an_error(tmp_path):
    path = tmp_path / "mm.onnx"
    path.write_bytes(matmul_graph(2, 2, 2).SerializeToString())
    with pytest.raises(ValueError, match="mm.onnx: no value for its input a"):
        graph_flops(path, {})
