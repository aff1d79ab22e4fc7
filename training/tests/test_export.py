"""Export: ONNX graphs match PyTorch, the golden streaming run reproduces, the manifest is complete
and a tampered folder is refused."""
import json
import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from facepolicy.model.config import ModelConfig  # noqa: E402
from facepolicy.contract.ddim import ddim_timesteps  # noqa: E402
from facepolicy.contract.export import export_model  # noqa: E402
from facepolicy.model.face_policy import FacePolicy  # noqa: E402
from facepolicy.contract.manifest import GRAPHS, SCHEMA_VERSION, Contract, ManifestError, read_manifest  # noqa: E402
from facepolicy.contract.runtimes import OnnxRuntime  # noqa: E402
from facepolicy.contract.runtimes import TorchRuntime
from facepolicy.contract.stream import run_stream  # noqa: E402

SMALL = dict(audio_channels=32, audio_dim=16, state_dim=16, gru_hidden=16, action_proj=16, down_dims=(32, 32),
             n_groups=4, cond_dim=32, step_embed_dim=16, train_timesteps=20, ddim_steps=3)


@pytest.fixture(scope="module")
def exported(template, tmp_path_factory):
    torch.manual_seed(0)
    cfg = ModelConfig(vertex_count=len(template.neutral), **SMALL)
    model = FacePolicy(cfg, template.neutral).eval()
    # Non-zero output weights: a freshly initialised U-Net predicts exactly zero motion, which
    # would make the parity checks below trivially true.
    with torch.no_grad():
        model.denoiser.out_proj.weight.normal_(0, 0.05)
        model.denoiser.out_proj.bias.normal_(0, 0.05)
    folder = export_model(model, template, tmp_path_factory.mktemp("models") / "small", trained=False)
    return model, folder


def load_golden(folder):
    index = json.loads((folder / "golden" / "index.json").read_text())

    def tensor(name):
        spec = index["tensors"][name]
        return np.fromfile(folder / "golden" / spec["file"], dtype="<" + {"float32": "f4", "int64": "i8"}[spec["dtype"]]).reshape(spec["shape"])

    return index, tensor


def test_onnx_graphs_match_pytorch_within_1e_4(exported):
    model, folder = exported
    rt = OnnxRuntime(folder, threads=1)
    cfg = model.cfg
    rng = np.random.default_rng(5)
    for batch in (1, 2):
        audio = (rng.standard_normal((batch, cfg.audio_window)) * 0.2).astype(np.float32)
        states = (model.template.numpy()[None, None] + rng.standard_normal((batch, cfg.n_obs, cfg.vertex_count, 3)) * 3e-3).astype(np.float32)
        noisy = rng.standard_normal((batch, cfg.horizon, cfg.action_channels)).astype(np.float32)
        steps = np.array([cfg.train_timesteps - 1, 3][:batch], np.int64)
        with torch.no_grad():
            f_t = model.encode_audio(torch.from_numpy(audio)).numpy()
            o_t = model.observe(torch.from_numpy(states), torch.from_numpy(f_t)).numpy()
            e_t = model.predict_noise(torch.from_numpy(noisy), torch.from_numpy(steps), torch.from_numpy(o_t)).numpy()
        f_o = rt.sessions["audio_encoder"].run(None, {"audio": audio})[0]
        o_o = rt.sessions["perception"].run(None, {"states": states, "audio_features": f_t})[0]
        e_o = rt.sessions["denoiser"].run(None, {"noisy_actions": noisy, "timestep": steps, "observation": o_t})[0]
        assert np.abs(f_o - f_t).max() <= 1e-4
        assert np.abs(o_o - o_t).max() <= 1e-4
        assert np.abs(e_o - e_t).max() <= 1e-4
        assert np.abs(e_t).max() > 0.1  # real outputs, not zeros


def test_golden_cases_reproduce_with_onnxruntime(exported):
    _, folder = exported
    index, tensor = load_golden(folder)
    rt = OnnxRuntime(folder, threads=1)
    for graph in GRAPHS:
        case = index["cases"][graph]
        feeds = {k: tensor(v) for k, v in case["inputs"].items()}
        outs = rt.sessions[graph].run(None, feeds)
        for (name, ref), got in zip(case["outputs"].items(), outs):
            np.testing.assert_allclose(got, tensor(ref), atol=1e-4, err_msg=f"{graph}.{name}")


def test_golden_stream_replays_exactly_and_matches_pytorch(exported):
    model, folder = exported
    index, tensor = load_golden(folder)
    stream = index["stream"]
    assert len(stream["steps"]) >= 3
    noises = [tensor(s["noise"]) for s in stream["steps"]]
    audio = tensor(stream["audio"])
    expected = tensor(stream["frames"])
    for runtime, tol in ((OnnxRuntime(folder, threads=1), 1e-6), (TorchRuntime(model), 1e-5)):
        result = run_stream(runtime, audio, noise=lambda i, shape: noises[i], initial_noise_scale=stream["noise_scale"])
        assert result.frames.shape == expected.shape == (stream["n_frames"], model.cfg.vertex_count, 3)
        np.testing.assert_allclose(result.frames, expected, atol=tol)
    # The frames moved: the golden run exercises the inverse and the accumulation.
    assert np.abs(expected[-1] - expected[0]).max() > 1e-5


def test_manifest_describes_the_runtime(exported):
    model, folder = exported
    m = read_manifest(folder)
    cfg = model.cfg
    assert m["fps"] == cfg.fps and m["sample_rate"] == cfg.sample_rate and m["vertex_count"] == cfg.vertex_count
    assert (m["windows"]["horizon"], m["windows"]["n_obs"], m["windows"]["n_act"]) == (16, 8, 8)
    assert m["windows"]["executed_slice"] == [7, 15]
    assert m["actions"] == {**m["actions"], "eps": cfg.eps, "beta": cfg.beta, "leak": cfg.leak}
    assert len(m["scheduler"]["alphas_cumprod"]) == cfg.train_timesteps
    assert m["scheduler"]["timesteps"]["3"] == ddim_timesteps(cfg.train_timesteps, 3)
    assert m["schema_version"] == SCHEMA_VERSION and m["scheduler"]["ddim_steps"] == cfg.ddim_steps
    assert m["windows"]["lookahead_samples"] == cfg.audio_window - cfg.audio_left - (cfg.n_obs * cfg.sample_rate) // int(cfg.fps)
    files = set(m["files"])
    assert {"audio_encoder.onnx", "perception.onnx", "denoiser.onnx", "template.glb", "golden/index.json"} <= files
    on_disk = {str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file() and p.name != "manifest.json"}
    assert on_disk == files
    assert len(m["regions"]["lip"]) > 0 and len(m["regions"]["upper_face"]) > 0


def test_altered_folder_is_refused(exported, tmp_path):
    _, folder = exported
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    with open(copy / "denoiser.onnx", "ab") as f:
        f.write(b"\0")
    with pytest.raises(ManifestError, match="denoiser.onnx: sha256"):
        OnnxRuntime(copy)
    (copy / "denoiser.onnx").unlink()
    with pytest.raises(ManifestError, match="missing"):
        read_manifest(copy)


def as_schema_1(m: dict) -> dict:
    """The shipped manifest as the first releases wrote it (schema 1: `default_steps`, no stored
    look-ahead, no closure guidance), whatever schema the shipped one has now."""
    m = json.loads(json.dumps(m))
    if m["schema_version"] >= 2:
        m["scheduler"]["default_steps"] = m["scheduler"].pop("ddim_steps")
        m["windows"].pop("lookahead_samples")
    m.pop("closure", None)
    m["graphs"].pop("closure", None)
    m["schema_version"] = 1
    return m


def test_contract_reads_schema_1_and_refuses_a_wrong_lookahead(exported, tmp_path):
    from facepolicy.template import SHIPPED_TEMPLATE

    v1 = as_schema_1(read_manifest(SHIPPED_TEMPLATE))
    c = Contract.from_manifest(v1)
    assert v1["schema_version"] == 1 and c.ddim_steps == v1["scheduler"]["default_steps"]
    assert c.lookahead_samples == 6668 and c.timesteps_for(1) == v1["scheduler"]["timesteps"]["1"]
    assert c.initial_noise_scale == v1["scheduler"]["initial_noise_scale"] and c.final_alphas_cumprod == 1.0
    _, folder = exported
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    m = json.loads((copy / "manifest.json").read_text())
    m["windows"]["lookahead_samples"] += 1
    (copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ManifestError, match="lookahead_samples is .* but its windows give"):
        read_manifest(copy)
    m["schema_version"] = 5
    (copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ManifestError, match="schema_version 5, this code reads 1, 2, 3 and 4"):
        read_manifest(copy)


def test_old_config_names_still_load():
    old = ModelConfig.from_dict({"n_vertices": 40, "inference_steps": 2, "noise_scale": 0.5})
    assert (old.vertex_count, old.ddim_steps, old.initial_noise_scale) == (40, 2, 0.5)
    with pytest.raises(ValueError, match="unknown model config keys"):
        ModelConfig.from_dict({"vertices": 40})


def test_ddim_timesteps_trailing_rule():
    assert ddim_timesteps(100, 4) == [99, 74, 49, 24]
    assert ddim_timesteps(100, 1) == [99]
    assert ddim_timesteps(100, 100) == list(range(99, -1, -1))
    # Halves round up (JavaScript's Math.round), not to even: 100 - 3 * 12.5 = 62.5 -> 63 -> t = 62.
    assert ddim_timesteps(100, 8)[3] == 62
    with pytest.raises(ValueError, match="1..100"):
        ddim_timesteps(100, 0)
