"""Decision: a conditional 1-D temporal U-Net in the style of diffusion policy's ConditionalUnet1D
(Conv1d + GroupNorm + Mish blocks, FiLM from the diffusion-step embedding and the observation).

The 8082 action channels meet the network only in two 1x1 convolutions at its ends; everything
between runs at a few hundred channels, which is what keeps K denoiser calls per policy step cheap.
The observation conditions twice: globally (flattened, through FiLM in every block) and locally
(per horizon frame, added to the input projection), so that lip shapes stay aligned with audio."""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F


class SinusoidalStepEmbedding(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        half = dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / (half - 1))
        self.register_buffer("freqs", freqs)

    def forward(self, t: torch.Tensor) -> torch.Tensor:  # (B,) -> (B, dim)
        arg = t.float()[:, None] * self.freqs[None, :]
        return torch.cat([arg.sin(), arg.cos()], dim=1)


class Conv1dBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, kernel: int, groups: int):
        super().__init__()
        self.conv = nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2)
        self.norm = nn.GroupNorm(groups, c_out)

    def forward(self, x):
        return F.mish(self.norm(self.conv(x)))


class ConditionalResidualBlock1D(nn.Module):
    """Two conv blocks; between them FiLM: per-channel scale and bias predicted from the condition."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel: int, groups: int):
        super().__init__()
        self.block1 = Conv1dBlock(c_in, c_out, kernel, groups)
        self.block2 = Conv1dBlock(c_out, c_out, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()
        self.c_out = c_out

    def forward(self, x, cond):
        h = self.block1(x)
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        h = self.block2(h * (1 + scale) + bias)
        return h + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """(noisy actions (B, H, C_act), step (B,), observation (B, H, obs_dim)) -> (B, H, C_act),
    the network's estimate of the clean actions. proj_dim: the width right after/before the
    C_act-channel 1x1 projections; down_dims: the widths of the U-Net's levels."""

    def __init__(self, action_dim: int, obs_dim: int, horizon: int, proj_dim: int = 64,
                 down_dims: tuple[int, ...] = (128, 192), kernel_size: int = 5, n_groups: int = 8,
                 step_embed_dim: int = 64, cond_dim: int = 128):
        super().__init__()
        k, g = kernel_size, n_groups
        e = step_embed_dim
        self.step_embed = nn.Sequential(SinusoidalStepEmbedding(e), nn.Linear(e, 4 * e), nn.Mish(), nn.Linear(4 * e, e))
        self.obs_embed = nn.Sequential(nn.Linear(horizon * obs_dim, cond_dim), nn.Mish())
        cond = e + cond_dim
        self.in_proj = nn.Conv1d(action_dim, proj_dim, 1)
        self.local_cond = nn.Conv1d(obs_dim, proj_dim, 1)

        dims = [proj_dim, *down_dims]
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
            last = i == len(dims) - 2
            self.down.append(nn.ModuleList([
                ConditionalResidualBlock1D(a, b, cond, k, g),
                ConditionalResidualBlock1D(b, b, cond, k, g),
                nn.Conv1d(b, b, 3, stride=2, padding=1) if not last else nn.Identity(),
            ]))
        mid = dims[-1]
        self.mid = nn.ModuleList([ConditionalResidualBlock1D(mid, mid, cond, k, g) for _ in range(2)])
        self.up = nn.ModuleList()
        rev = list(reversed(dims[1:]))
        for i, (a, b) in enumerate(zip(rev[:-1], rev[1:])):
            self.up.append(nn.ModuleList([
                ConditionalResidualBlock1D(2 * a, b, cond, k, g),
                ConditionalResidualBlock1D(b, b, cond, k, g),
                nn.ConvTranspose1d(b, b, 4, stride=2, padding=1),
            ]))
        self.final = nn.Sequential(Conv1dBlock(dims[1], proj_dim, k, g))
        self.out_proj = nn.Conv1d(proj_dim, action_dim, 1)
        # Start at "predict no motion": the first steps of training then see sensible reconstructions.
        nn.init.zeros_(self.out_proj.weight)
        nn.init.zeros_(self.out_proj.bias)

    def forward(self, noisy: torch.Tensor, step: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        cond = torch.cat([self.step_embed(step), self.obs_embed(obs.flatten(1))], dim=1)
        x = self.in_proj(noisy.transpose(1, 2)) + self.local_cond(obs.transpose(1, 2))
        skips = []
        for block1, block2, down in self.down:
            x = block2(block1(x, cond), cond)
            skips.append(x)
            x = down(x)
        for block in self.mid:
            x = block(x, cond)
        for block1, block2, up in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = up(block2(block1(x, cond), cond))
        x = self.final(x)
        return self.out_proj(x).transpose(1, 2)
