"""DDPM training noise and the DDIM sampler (eta = 0), in numpy so the streaming loop needs no torch.

Schedule: the cosine ("squaredcos_cap_v2") betas of Nichol & Dhariwal, as diffusion policy uses,
over T training steps. DDIM timesteps use "trailing" spacing (Lin et al., 2024): the first step
always starts at t = T-1, where the sample is pure noise, which matters with only a few steps.
The exporter writes the schedule, the timesteps and the final alpha-bar into the manifest; a
runtime reads them from there (contract.manifest.Contract), never from these functions.
"""
from __future__ import annotations

import math

import numpy as np

FINAL_ALPHAS_CUMPROD = 1.0  # alpha-bar after the last DDIM step: the clean sample


def cosine_betas(train_timesteps: int, max_beta: float = 0.999) -> np.ndarray:
    def alpha_bar(t):
        return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2

    t = train_timesteps
    return np.array([min(1 - alpha_bar((i + 1) / t) / alpha_bar(i / t), max_beta) for i in range(t)], np.float64)


def alphas_cumprod(train_timesteps: int) -> np.ndarray:
    """alpha-bar_t for t = 0 .. T-1 (float64; the manifest stores it)."""
    return np.cumprod(1.0 - cosine_betas(train_timesteps))


def ddim_timesteps(train_timesteps: int, steps: int) -> list[int]:
    """Trailing spacing: t_i = floor(T - i*T/K + 1/2) - 1, i = 0..K-1 (descending, first = T-1).
    (floor(x + 1/2), not Python's round(), which rounds halves to even: JavaScript cannot.)"""
    if not 1 <= steps <= train_timesteps:
        raise ValueError(f"DDIM step count must be in 1..{train_timesteps}, got {steps}")
    return [math.floor(train_timesteps - i * train_timesteps / steps + 0.5) - 1 for i in range(steps)]


def ddim_step(sample: np.ndarray, eps_hat: np.ndarray, a_t: float, a_prev: float) -> np.ndarray:
    """One deterministic DDIM update from alpha-bar a_t to a_prev (the final alpha-bar after the
    last step). Float32 arithmetic with float64 schedule constants cast once."""
    a_t, a_prev = np.float32(a_t), np.float32(a_prev)
    x0 = (sample - np.sqrt(np.float32(1) - a_t) * eps_hat) / np.sqrt(a_t)
    return (np.sqrt(a_prev) * x0 + np.sqrt(np.float32(1) - a_prev) * eps_hat).astype(np.float32)


def ddim_sample(denoise, noise: np.ndarray, timesteps: list[int], acp: np.ndarray,
                final_acp: float = FINAL_ALPHAS_CUMPROD) -> np.ndarray:
    """Run the DDIM steps `timesteps` (descending) from `noise`; denoise(sample, t) -> predicted noise."""
    x = noise.astype(np.float32)
    for i, t in enumerate(timesteps):
        a_prev = acp[timesteps[i + 1]] if i + 1 < len(timesteps) else final_acp
        x = ddim_step(x, denoise(x, t), acp[t], a_prev)
    return x
