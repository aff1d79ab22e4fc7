"""3DFacePolicy: perception (audio encoder + state encoder + GRU) and decision (conditional U-Net
denoiser), with the training losses L = 1 L_diff + 2 L_rec + 0.5 L_vel (+ an auxiliary viseme loss and, when
configured, extra weight on the lip region).

The denoiser predicts noise (epsilon-prediction), but parametrised through the clean sample:
the U-Net outputs clean actions x0_hat and eps_hat = (a_t - sqrt(abar_t) x0_hat) / sqrt(1 - abar_t).
Why: the U-Net squeezes 8082 action channels through a 64-wide projection, so it could never
output the part of the noise outside the (low-dimensional) space that real face motion spans;
written this way that part of eps_hat is exact by construction, and DDIM removes all the noise.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from ..animation.visemes import VISEME_ID
from ..contract import actions as A
from ..contract.closure import VISEME as CLOSURE_VISEME
from ..contract.ddim import alphas_cumprod
from ..contract.windows import feature_positions
from .config import ModelConfig
from .encoders import AudioEncoder, HubertAudioEncoder, Perception, WhisperAudioEncoder
from .unet import ConditionalUnet1D

MIN_SNR_GAMMA = 5.0


class FacePolicy(nn.Module):
    def __init__(self, cfg: ModelConfig, template: np.ndarray | torch.Tensor, lip: np.ndarray | None = None):
        """lip: the dataset's lip-region vertex indices, needed only to train with cfg.loss_lip > 0."""
        super().__init__()
        template = torch.as_tensor(np.asarray(template, np.float32))
        if template.shape != (cfg.vertex_count, 3):
            raise ValueError(f"template has shape {tuple(template.shape)}, config expects ({cfg.vertex_count}, 3)")
        if lip is not None and len(lip) and (int(np.min(lip)) < 0 or int(np.max(lip)) >= cfg.vertex_count):
            raise ValueError(f"lip vertex indices reach {int(np.max(lip))}, outside the {cfg.vertex_count} vertices")
        self.cfg = cfg
        self.register_buffer("template", template)
        # Not persistent: a loss detail, so checkpoints and exported graphs stay the same.
        self.register_buffer("lip", torch.as_tensor(np.asarray(lip if lip is not None else [], np.int64)),
                             persistent=False)
        self.register_buffer("acp", torch.tensor(alphas_cumprod(cfg.train_timesteps), dtype=torch.float32))
        self.audio_encoder = audio_encoder(cfg)
        self.perception = Perception(template, cfg.audio_dim, cfg.state_dim, cfg.gru_hidden, cfg.state_scale)
        self.denoiser = ConditionalUnet1D(cfg.action_channels, cfg.obs_dim, cfg.horizon, cfg.action_proj, cfg.down_dims,
                                          cfg.kernel_size, cfg.n_groups, cfg.step_embed_dim, cfg.cond_dim)
        self.viseme_head = nn.Linear(cfg.audio_dim, cfg.n_visemes)

    # --- the exported graphs -----------------------------------------------------------
    def encode_audio(self, audio: torch.Tensor) -> torch.Tensor:
        return self.audio_encoder(audio)

    def observe(self, states: torch.Tensor, audio_features: torch.Tensor) -> torch.Tensor:
        return self.perception(states, audio_features)

    def predict_clean(self, noisy: torch.Tensor, step: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        return self.denoiser(noisy, step, obs)

    def predict_noise(self, noisy: torch.Tensor, step: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        a = self.acp[step].view(-1, 1, 1)
        x0 = self.denoiser(noisy, step, obs)
        return (noisy - a.sqrt() * x0) / (1 - a).sqrt()

    def detect_closure(self, audio_features: torch.Tensor) -> torch.Tensor:
        """(B, H, A) -> (B, H): the viseme head's probability of sealed lips (/p b m/), the optional
        fourth graph that closure guidance reads (contract/closure.py)."""
        return torch.softmax(self.viseme_head(audio_features), dim=-1)[..., VISEME_ID[CLOSURE_VISEME]]

    # --- training ------------------------------------------------------------------------------
    def forward(self, batch: dict[str, torch.Tensor], viseme_weight: float = 0.0) -> dict[str, torch.Tensor]:
        """The losses: forward() is what DistributedDataParallel wraps."""
        return self.losses(batch, viseme_weight)

    def losses(self, batch: dict[str, torch.Tensor], viseme_weight: float = 0.0,
               generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """batch: audio (B, W), states (B, N_obs, V, 3) observed history, start (B, V, 3) = x^{n_0},
        targets (B, H, V, 3) = x^{n_0+1..n_0+H}, actions (B, H, V*3), visemes (B, H) (-1 = unknown)."""
        cfg = self.cfg
        b = batch["audio"].shape[0]
        feats = self.encode_audio(batch["audio"])
        obs = self.observe(batch["states"], feats)
        a0 = batch["actions"]
        if cfg.decoder == "regression":
            # The deterministic baseline: one call on a zero input; "diff" is then the clean-target MSE.
            x0_hat = self.predict_clean(torch.zeros_like(a0), torch.zeros(b, dtype=torch.long, device=a0.device), obs)
            l_diff = ((x0_hat - a0) ** 2).mean()
        else:
            t = torch.randint(0, cfg.train_timesteps, (b,), device=a0.device, generator=generator)
            noise = torch.randn(a0.shape, device=a0.device, generator=generator)
            acp = self.acp[t].view(-1, 1, 1)
            noisy = acp.sqrt() * a0 + (1 - acp).sqrt() * noise
            x0_hat = self.predict_clean(noisy, t, obs)
            eps_hat = (noisy - acp.sqrt() * x0_hat) / (1 - acp).sqrt()
            # Min-SNR weighting (Hang et al., 2023) keeps the nearly-clean timesteps from dominating.
            snr = (acp / (1 - acp)).view(-1)
            weight = torch.clamp(snr, max=MIN_SNR_GAMMA) / snr
            l_diff = (weight * ((eps_hat - noise) ** 2).mean(dim=(1, 2))).mean()

        # Vertices from the predicted clean actions, accumulated from the true x^{n_0};
        # errors measured in units of 1/eps metres so that the loss weights mean what they say.
        if cfg.representation == "vertex":  # ablation: the prediction is the offsets themselves
            pred = self.template + x0_hat.view(b, cfg.horizon, cfg.vertex_count, 3) / cfg.eps
        else:
            pred = A.accumulate_torch(batch["start"], x0_hat.view(b, cfg.horizon, cfg.vertex_count, 3),
                                      self.template, cfg.eps, cfg.beta, cfg.leak)
        target = batch["targets"]
        l_rec = (((pred - target) * cfg.eps) ** 2).mean()
        prev_pred = torch.cat([batch["start"].unsqueeze(1), pred[:, :-1]], dim=1)
        prev_true = torch.cat([batch["start"].unsqueeze(1), target[:, :-1]], dim=1)
        l_vel = ((((pred - prev_pred) - (target - prev_true)) * cfg.eps) ** 2).mean()

        out = {"diff": l_diff, "rec": l_rec, "vel": l_vel}
        weights = {"diff": cfg.loss_diff, "rec": cfg.loss_rec, "vel": cfg.loss_vel}
        if cfg.loss_lip > 0:
            if len(self.lip) == 0:
                raise ValueError(f"loss_lip = {cfg.loss_lip} needs the dataset's lip vertex indices: "
                                 "pass them as FacePolicy(cfg, template, lip)")
            out["lip"] = (((pred[:, :, self.lip] - target[:, :, self.lip]) * cfg.eps) ** 2).mean()
            weights["lip"] = cfg.loss_lip
        total = sum(weights[k] * v for k, v in out.items())
        visemes = batch.get("visemes")
        if visemes is not None and (visemes >= 0).any():
            logits = self.viseme_head(feats)
            labels = visemes.reshape(-1)
            class_weight = None
            if cfg.viseme_balance > 0:
                counts = torch.bincount(labels[labels >= 0], minlength=cfg.n_visemes).float()
                # Absent classes are never a target, so their (clamped) weight is never read.
                class_weight = counts.clamp(min=1) ** -cfg.viseme_balance
            # With class weights the mean is over the weights of the labelled frames: a weighted average.
            out["viseme"] = F.cross_entropy(logits.reshape(-1, cfg.n_visemes), labels, weight=class_weight,
                                            ignore_index=-1)
            total = total + viseme_weight * out["viseme"]
        out["total"] = total
        return out


def audio_encoder(cfg: ModelConfig) -> nn.Module:
    """The config's audio encoder: raw window (B, W) -> one feature per horizon frame (B, H, audio_dim)."""
    args = (cfg.audio_window, feature_positions(cfg), cfg.audio_dim)
    if cfg.audio_encoder == "hubert":
        return HubertAudioEncoder(cfg.hubert_dir, *args, frozen=cfg.hubert_frozen)
    if cfg.audio_encoder == "whisper":
        return WhisperAudioEncoder(*args, frozen=cfg.whisper_frozen, int8=cfg.whisper_int8)
    return AudioEncoder(*args, cfg.sample_rate, cfg.n_fft, cfg.hop, cfg.n_mels, cfg.audio_channels)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
