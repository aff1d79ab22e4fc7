"""`facepolicy quantize`: an exported model's perception and denoiser weights are stored as int8,
one scale per output channel; the graphs shrink, compute nearly what they computed, the golden
run and the two graphs' cases are made again through them, the rest of the folder is untouched,
and misuse is a one-line error."""
import numpy as np
import pytest

pytest.importorskip("torch")

from facepolicy.cli import main  # noqa: E402
from facepolicy.contract.manifest import read_manifest  # noqa: E402
from facepolicy.contract.runtimes import OnnxRuntime  # noqa: E402
from golden_replay import golden, replay_golden_stream  # noqa: E402
from test_closure_probe import folder_bytes, retrofit_source  # noqa: E402


@pytest.fixture(scope="module")
def quantized(tmp_path_factory):
    root, source, before = retrofit_source(tmp_path_factory, "quantize")
    assert main(["quantize", str(source), "--out", str(root / "int8")]) == 0
    return root / "int8", source, before


def int8_initializers(path):
    import onnx

    return [i for i in onnx.load(str(path)).graph.initializer if i.data_type == onnx.TensorProto.INT8]


def test_the_two_graphs_shrink_and_nothing_else_changes(quantized):
    out, source, before = quantized
    src, m = read_manifest(source), read_manifest(out)  # every hash checked
    assert m["files"]["audio_encoder.onnx"] == src["files"]["audio_encoder.onnx"]
    assert m["graphs"] == src["graphs"] and (out / "template.glb").read_bytes() == (source / "template.glb").read_bytes()
    for g in ("perception", "denoiser"):
        file = m["graphs"][g]["file"]
        assert len(int8_initializers(out / file)) == m["training"]["int8_weights"][g] > 0
        assert (out / file).stat().st_size < 0.7 * (source / file).stat().st_size
    assert folder_bytes(source) == before


def test_the_graphs_compute_nearly_what_they_did(quantized):
    """The same golden inputs through the float16 and the int8 graphs: int8 per output channel
    moves each output by a small fraction of its spread."""
    out, source, _ = quantized
    index, tensor = golden(source)
    old, new = OnnxRuntime(source, threads=1), OnnxRuntime(out, threads=1)
    for g in ("perception", "denoiser"):
        feeds = {k: tensor(v) for k, v in index["cases"][g]["inputs"].items()}
        a, b = (r.sessions[g].run(None, feeds)[0] for r in (old, new))
        assert not np.array_equal(a, b)
        assert np.abs(a - b).max() < 0.05 * a.std(), g


def test_the_golden_run_and_cases_are_the_new_graphs(quantized):
    out = quantized[0]
    np.testing.assert_allclose(*replay_golden_stream(out), atol=1e-5)
    index, tensor = golden(out)
    rt = OnnxRuntime(out, threads=1)
    for g in ("audio_encoder", "perception", "denoiser"):
        case = index["cases"][g]
        got = rt.sessions[g].run(None, {k: tensor(v) for k, v in case["inputs"].items()})[0]
        np.testing.assert_allclose(got, tensor(next(iter(case["outputs"].values()))), atol=1e-5)
    assert {t["file"] for t in index["tensors"].values()} == {p.name for p in (out / "golden").glob("*.bin")}


def test_misuse_is_a_message(quantized, tmp_path):
    out, source, _ = quantized
    with pytest.raises(SystemExit, match="is the model folder itself"):
        main(["quantize", str(source), "--out", str(source)])
    with pytest.raises(SystemExit, match="int8-stored already"):
        main(["quantize", str(out), "--out", str(tmp_path / "again")])
    assert not (tmp_path / "again").exists()
