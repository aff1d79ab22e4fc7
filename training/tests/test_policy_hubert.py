"""HuBERT behind the audio-encoder boundary: loaded from a local folder only (here a tiny randomly
initialised HubertConfig), trains, exports to ONNX and matches onnxruntime."""
import numpy as np
import pytest

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

from facepolicy.model.config import ModelConfig  # noqa: E402
from facepolicy.model.face_policy import FacePolicy  # noqa: E402

SMALL = dict(audio_channels=32, audio_dim=16, state_dim=16, gru_hidden=16, action_proj=16, down_dims=(32, 32),
             n_groups=4, cond_dim=32, step_embed_dim=16, train_timesteps=20, ddim_steps=2, vertex_count=40)


@pytest.fixture(scope="module")
def hubert_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hubert-tiny")
    config = transformers.HubertConfig(hidden_size=32, num_hidden_layers=2, num_attention_heads=4, intermediate_size=64,
                                       conv_dim=(16, 16, 16, 16, 16, 16, 16), num_conv_pos_embeddings=16,
                                       num_conv_pos_embedding_groups=4)
    torch.manual_seed(0)
    transformers.HubertModel(config).save_pretrained(folder)
    return folder


def model_with(hubert_dir, frozen=True):
    cfg = ModelConfig(audio_encoder="hubert", hubert_dir=str(hubert_dir), hubert_frozen=frozen, **SMALL)
    rng = np.random.default_rng(0)
    return FacePolicy(cfg, rng.standard_normal((40, 3)).astype(np.float32) * 0.05)


def test_missing_folder_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="never downloaded"):
        model_with(tmp_path / "nothing")
    with pytest.raises(ValueError, match="hubert_dir"):
        ModelConfig(audio_encoder="hubert")


def test_hubert_features_per_frame_and_frozen_weights_stay_put(hubert_dir):
    model = model_with(hubert_dir)
    cfg = model.cfg
    audio = torch.randn(2, cfg.audio_window) * 0.1
    feats = model.encode_audio(audio)
    assert feats.shape == (2, cfg.horizon, cfg.audio_dim)
    before = {k: v.clone() for k, v in model.audio_encoder.hubert.state_dict().items()}
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-2)
    batch = {"audio": audio, "states": model.template.expand(2, cfg.n_obs, -1, -1).contiguous(),
             "start": model.template.expand(2, -1, -1).contiguous(),
             "targets": model.template.expand(2, cfg.horizon, -1, -1) + 1e-3,
             "actions": torch.randn(2, cfg.horizon, cfg.action_channels), "visemes": torch.zeros(2, cfg.horizon, dtype=torch.long)}
    proj_before = model.audio_encoder.proj.weight.clone()
    loss = model(batch, 0.5)["total"]
    loss.backward()
    opt.step()
    assert all(torch.equal(before[k], v) for k, v in model.audio_encoder.hubert.state_dict().items())
    assert not torch.equal(proj_before, model.audio_encoder.proj.weight)


def test_hubert_audio_graph_exports_and_matches_onnxruntime(hubert_dir, tmp_path):
    import onnxruntime as ort

    from facepolicy.contract.graphs import export_graphs

    model = model_with(hubert_dir).eval()
    export_graphs(model, tmp_path)
    sess = ort.InferenceSession(str(tmp_path / "audio_encoder.onnx"), providers=["CPUExecutionProvider"])
    audio = (np.random.default_rng(1).standard_normal((1, model.cfg.audio_window)) * 0.1).astype(np.float32)
    with torch.no_grad():
        ref = model.encode_audio(torch.from_numpy(audio)).numpy()
    got = sess.run(None, {"audio": audio})[0]
    assert np.abs(got - ref).max() <= 1e-4
