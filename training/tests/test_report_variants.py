"""The ablation options the report trains (model/config.py fields whose defaults are the paper's
model): each changes exactly what it says, and a perfect prediction still reconstructs the truth."""
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from facepolicy.contract import actions as A
from facepolicy.training.batches import SequencePool, make_example
from facepolicy.model.config import ModelConfig
from facepolicy.model.face_policy import FacePolicy
from facepolicy.report.variants import (
    NO_SCALING_BETA,
    all_variants,
    select,
    whole_sequence_overrides,
)

V = 30
SMALL = dict(vertex_count=V, audio_channels=16, audio_dim=16, state_dim=16, gru_hidden=16, action_proj=8,
             down_dims=(16, 16), n_groups=4, cond_dim=16, step_embed_dim=16, train_timesteps=20, ddim_steps=2)


def clip(frames=60, seed=0):
    rng = np.random.default_rng(seed)
    template = rng.standard_normal((V, 3)).astype(np.float32) * 0.05
    t = np.arange(frames)[:, None, None]
    motion = 0.004 * np.sin(t / 4.0 + rng.uniform(0, 6, (1, V, 3)))  # up to 4 mm, smooth
    audio = rng.standard_normal(int(frames / 30 * 16000)).astype(np.float32) * 0.1
    return template, (template + motion).astype(np.float32), audio


def batch_of(cfg, template, vertices, audio, starts):
    ex = [make_example(cfg, template, audio, vertices, None, c) for c in starts]
    return {k: torch.from_numpy(np.stack([e[k] for e in ex])) for k in ex[0]}


@pytest.mark.parametrize("representation", ["action", "vertex"])
def test_a_perfect_prediction_reconstructs_the_truth_in_either_representation(representation, monkeypatch):
    cfg = ModelConfig(**SMALL, representation=representation)
    template, vertices, audio = clip()
    batch = batch_of(cfg, template, vertices, audio, [0, 9, 30])
    if representation == "vertex":
        expected = (batch["targets"].numpy() - template) * cfg.eps
        np.testing.assert_allclose(batch["actions"].numpy().reshape(expected.shape), expected, rtol=1e-6, atol=1e-6)
    model = FacePolicy(cfg, template)
    monkeypatch.setattr(model, "predict_clean", lambda noisy, t, obs: batch["actions"])
    losses = model.losses(batch)
    assert float(losses["rec"]) < 1e-6 and float(losses["vel"]) < 1e-6


def test_vertex_representation_targets_are_not_actions():
    template, vertices, audio = clip()
    a = make_example(ModelConfig(**SMALL), template, audio, vertices, None, 20)["actions"]
    v = make_example(ModelConfig(**SMALL, representation="vertex"), template, audio, vertices, None, 20)["actions"]
    assert np.abs(a - v).max() > 0.5  # offsets of up to 4 mm (x eps) vs frame-to-frame steps


def test_regression_loss_is_deterministic_and_diffusion_loss_is_not():
    template, vertices, audio = clip()
    for decoder, same in (("regression", True), ("diffusion", False)):
        cfg = ModelConfig(**SMALL, decoder=decoder)
        torch.manual_seed(0)
        model = FacePolicy(cfg, template)
        with torch.no_grad():
            model.denoiser.out_proj.weight.normal_(0, 0.1)
        batch = batch_of(cfg, template, vertices, audio, [0, 9, 30])
        l1 = model.losses(batch, generator=torch.Generator().manual_seed(1))["total"].item()
        l2 = model.losses(batch, generator=torch.Generator().manual_seed(2))["total"].item()
        assert (l1 == l2) is same


def test_loss_weights_enter_the_total():
    template, vertices, audio = clip()
    batch = batch_of(ModelConfig(**SMALL), template, vertices, audio, [0, 9])
    for weights in ({}, {"loss_rec": 0.0}, {"loss_vel": 0.0}, {"loss_diff": 0.0}):
        cfg = ModelConfig(**SMALL, **weights)
        torch.manual_seed(0)
        out = FacePolicy(cfg, template).losses(batch, generator=torch.Generator().manual_seed(0))
        want = cfg.loss_diff * out["diff"] + cfg.loss_rec * out["rec"] + cfg.loss_vel * out["vel"]
        assert torch.allclose(out["total"], want)
    with pytest.raises(ValueError, match="loss weights"):
        ModelConfig(**SMALL, loss_diff=0.0, loss_rec=0.0, loss_vel=0.0)


def test_lip_loss_is_the_lip_vertices_reconstruction_error_and_enters_the_total(monkeypatch):
    template, vertices, audio = clip()
    lip = np.array([2, 5, 7, 11])
    cfg = ModelConfig(**SMALL, loss_lip=3.0)
    batch = batch_of(cfg, template, vertices, audio, [0, 9, 30])
    model = FacePolicy(cfg, template, lip)
    # A prediction that is exact except for a 1 mm offset of one lip vertex's y in every frame.
    wrong = batch["actions"].clone().view(3, cfg.horizon, V, 3)
    wrong[:, 0, 5, 1] += 1.0  # a 1 mm step (actions are eps = 1e3 x metres) at the first frame; it decays by the leak
    monkeypatch.setattr(model, "predict_clean", lambda noisy, t, obs: wrong.view(3, cfg.horizon, -1))
    out = model.losses(batch, generator=torch.Generator().manual_seed(0))
    pred = A.accumulate_torch(batch["start"], wrong, model.template, cfg.eps, cfg.beta, cfg.leak)
    want = (((pred[:, :, lip] - batch["targets"][:, :, lip]) * cfg.eps) ** 2).mean()
    assert torch.allclose(out["lip"], want) and float(out["lip"]) > 0.02
    # L_rec spreads the same error over all 30 vertices, L_lip over the 4 lip vertices: 7.5 times more.
    assert float(out["lip"]) == pytest.approx(7.5 * float(out["rec"]), rel=1e-4)
    total = cfg.loss_diff * out["diff"] + cfg.loss_rec * out["rec"] + cfg.loss_vel * out["vel"] + 3.0 * out["lip"]
    assert torch.allclose(out["total"], total)
    assert "lip" not in FacePolicy(ModelConfig(**SMALL), template).losses(batch)  # off by default: the paper's loss


def test_lip_loss_needs_valid_lip_indices_and_leaves_checkpoints_alone():
    template, _, _ = clip()
    cfg = ModelConfig(**SMALL, loss_lip=1.0)
    _, vertices, audio = clip()
    with pytest.raises(ValueError, match="lip vertex indices"):  # loading for inference needs none
        FacePolicy(cfg, template).losses(batch_of(cfg, template, vertices, audio, [0]))
    with pytest.raises(ValueError, match="outside the 30 vertices"):
        FacePolicy(cfg, template, np.array([3, 30]))
    with pytest.raises(ValueError, match="loss weights"):
        ModelConfig(**SMALL, loss_lip=-1.0)
    # The lip indices are a training detail: not in the state dict, so exported graphs are unchanged.
    assert "lip" not in FacePolicy(cfg, template, np.array([1, 2])).state_dict()
    # A config saved before the field existed still loads, as the paper's loss.
    d = ModelConfig(**SMALL).to_dict()
    del d["loss_lip"]
    assert ModelConfig.from_dict(d).loss_lip == 0.0


def test_class_balanced_viseme_loss_weights_rare_classes_up():
    import torch.nn.functional as F

    template, vertices, audio = clip()
    torch.manual_seed(0)
    plain = FacePolicy(ModelConfig(**SMALL), template)
    balanced = FacePolicy(ModelConfig(**SMALL, viseme_balance=0.5), template)
    balanced.load_state_dict(plain.state_dict())
    batch = batch_of(plain.cfg, template, vertices, audio, [0, 9, 30])
    labels = torch.full_like(batch["visemes"], 10)  # mostly one vowel class...
    labels[:, 3] = 1  # ...and one closure frame (PP) per window
    labels[0, 0] = -1  # unknown frames stay out
    batch["visemes"] = labels
    g = lambda: torch.Generator().manual_seed(0)
    logits = plain.viseme_head(plain.encode_audio(batch["audio"])).reshape(-1, plain.cfg.n_visemes)
    ce = F.cross_entropy(logits, labels.reshape(-1), reduction="none", ignore_index=-1)
    flat = labels.reshape(-1)
    w = torch.where(flat == 1, 3.0 ** -0.5, torch.where(flat == 10, 44.0 ** -0.5, 0.0))  # 3 PP, 44 vowel frames
    with torch.no_grad():
        assert torch.allclose(plain.losses(batch, 1.0, generator=g())["viseme"], ce[flat >= 0].mean(), atol=1e-6)
        assert torch.allclose(balanced.losses(batch, 1.0, generator=g())["viseme"], (w * ce).sum() / w.sum(), atol=1e-6)
    with pytest.raises(ValueError, match="viseme_balance"):
        ModelConfig(**SMALL, viseme_balance=2.0)


def test_whole_sequence_windows_start_at_the_first_frame():
    template, vertices, audio = clip(frames=50)
    from facepolicy.datasets.base import Sequence

    seq = Sequence("s", "spk", "en", audio, vertices)
    cfg = ModelConfig(**{**SMALL, **whole_sequence_overrides(50)})
    assert cfg.horizon == 64 and cfg.n_obs == 1 and cfg.n_act == 64
    pool = SequencePool(lambda i, r: seq, ["s"], 2, np.random.default_rng(0))
    b = pool.batch(cfg, template, 5)
    np.testing.assert_array_equal(b["start"], np.repeat(vertices[None, 0], 5, 0))  # every window starts at x^0
    np.testing.assert_allclose(b["targets"][:, :49], np.repeat(vertices[None, 1:], 5, 0))
    with pytest.raises(ValueError, match="whole_sequence needs n_obs = 1"):
        ModelConfig(**SMALL, whole_sequence=True)


def test_without_adaptive_scaling_actions_are_eps_times_displacements():
    template, vertices, _ = clip()
    d = A.displacements(np.concatenate([template[None], vertices]), template, 0.03)
    d = d * 30  # far beyond the data's largest frame-to-frame motion
    a = A.scale(d, 1000.0, NO_SCALING_BETA)
    np.testing.assert_allclose(a, d.astype(np.float64) * 1000.0, rtol=1.2e-7, atol=0)  # float32 rounding only
    np.testing.assert_allclose(A.unscale(a, 1000.0, NO_SCALING_BETA), d, rtol=1e-6, atol=1e-9)
    # ...while the paper's beta does scale (a little, in metres: see the report's note).
    assert not np.array_equal(A.scale(d, 1000.0, 0.1), a)


def test_variant_table_and_selection():
    vs = all_variants(242)
    slugs = [v.slug for v in vs]
    assert slugs[:4] == ["full", "regression", "jaw", "static"] and len(set(slugs)) == 15
    assert [v.overrides["loss_lip"] for v in vs if v.slug.startswith("lip")] == [0.25, 1.0]
    assert [v.slug for v in vs if v.seeds == 3] == ["full", "regression", "no-action"]
    for v in vs:  # every override is a valid model config
        if v.kind == "trained":
            ModelConfig(**{**SMALL, **v.overrides})
    assert next(v for v in vs if v.slug == "no-policy").overrides["horizon"] == 256
    assert [v.slug for v in select(vs, "h8, full")] == ["h8", "full"]
    with pytest.raises(ValueError, match="unknown variant.*nope"):
        select(vs, "full,nope")


def test_exportable_only_for_the_contracts_method():
    assert ModelConfig().exportable and ModelConfig(horizon=24, n_obs=12, n_act=12).exportable
    assert not ModelConfig(representation="vertex").exportable
    assert not ModelConfig(decoder="regression").exportable
    with pytest.raises(ValueError, match="representation"):
        ModelConfig(representation="pixels")


def test_export_refuses_an_ablation_checkpoint(tmp_path):
    from facepolicy.cli import main
    from facepolicy.model.checkpoint import save_checkpoint

    cfg = ModelConfig(**{**SMALL, "vertex_count": 2694}, representation="vertex")
    model = FacePolicy(cfg, np.zeros((2694, 3), np.float32))
    save_checkpoint(tmp_path / "a.pt", {"config": cfg.to_dict(), "model": model.state_dict(), "ema": model.state_dict()})
    with pytest.raises(SystemExit, match="representation 'vertex'.*cannot describe"):
        main(["export", str(tmp_path / "a.pt"), "--out", str(tmp_path / "model")])
    assert not (tmp_path / "model").exists()
