"""The reference streaming loop: the exact algorithm the browser runs (docs/model-contract.md
spells it out line by line). Audio in, N_act frames out per policy step, closed loop on the
generated vertex states. Backend-agnostic: a runtime provides the three graphs (onnxruntime
sessions for shipped models, the PyTorch module during evaluation)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from . import actions as A
from .config import ModelConfig
from .diffusion import alphas_cumprod, ddim_step, ddim_timesteps
from .windows import audio_window, frames_for_samples, policy_steps


class PolicyRuntime(Protocol):
    cfg: ModelConfig
    template: np.ndarray  # (V, 3)

    def encode_audio(self, window: np.ndarray) -> np.ndarray: ...  # (W,) -> (H, audio_dim)

    def observe(self, states: np.ndarray, features: np.ndarray) -> np.ndarray: ...  # (N_obs,V,3),(H,A) -> (H,obs)

    def predict_noise(self, noisy: np.ndarray, t: int, obs: np.ndarray) -> np.ndarray: ...  # (H,C) -> (H,C)


@dataclass
class StreamResult:
    frames: np.ndarray  # (T, V, 3): x^0 .. x^{T-1}
    clamped_actions: int = 0  # actions outside the inverse's domain (clamped; a sign of a broken model)
    steps: list[dict] = field(default_factory=list)  # per-step intermediates when recorded


def gaussian_noise(seed: int) -> Callable[[int, tuple], np.ndarray]:
    rng = np.random.default_rng(seed)
    return lambda step, shape: rng.standard_normal(shape, dtype=np.float32)


class PolicyStream:
    """Incremental form of the loop: feed audio as it arrives, collect frames as they are made."""

    def __init__(self, runtime: PolicyRuntime, steps: int | None = None,
                 noise: Callable[[int, tuple], np.ndarray] | None = None, record: bool = False,
                 noise_scale: float | None = None):
        self.rt, self.cfg = runtime, runtime.cfg
        cfg = self.cfg
        self.k = steps or cfg.inference_steps
        self.noise_scale = cfg.noise_scale if noise_scale is None else noise_scale
        self.timesteps = ddim_timesteps(cfg.train_timesteps, self.k)
        self.acp = alphas_cumprod(cfg.train_timesteps)
        self.noise = noise or gaussian_noise(0)
        self.record = record
        self.template = np.asarray(runtime.template, np.float32)
        # The state history starts as N_obs copies of the neutral template: x^{-N_obs+1} .. x^0.
        self.history = np.repeat(self.template[None], cfg.n_obs, axis=0)
        self.c = 0  # current frame: the newest state in the history is x^c
        self.step_index = 0
        self.clamped = 0
        self.steps: list[dict] = []

    def step(self, audio: np.ndarray) -> np.ndarray:
        """One policy step on the full audio buffer known so far (zeros beyond it): N_act frames."""
        cfg, rt = self.cfg, self.rt
        window = audio_window(cfg, audio, self.c)
        features = rt.encode_audio(window)
        obs = rt.observe(self.history, features)
        shape = (cfg.horizon, cfg.action_channels)
        noise = np.asarray(self.noise(self.step_index, shape), np.float32).reshape(shape)
        if cfg.decoder == "regression":  # ablation (report): one deterministic call, no noise
            noise = np.zeros(shape, np.float32)
            sample = rt.predict_clean(noise, 0, obs)
        else:
            sample = noise * np.float32(self.noise_scale)
            for i, t in enumerate(self.timesteps):
                t_prev = self.timesteps[i + 1] if i + 1 < len(self.timesteps) else -1
                sample = ddim_step(sample, rt.predict_noise(sample, t, obs), t, t_prev, self.acp)
        executed = sample[cfg.n_obs - 1:cfg.n_obs - 1 + cfg.n_act].reshape(cfg.n_act, cfg.n_vertices, 3)
        if cfg.representation == "vertex":  # ablation (report): the sample is the offsets themselves
            frames = (self.template + executed / np.float32(cfg.eps)).astype(np.float32)
        else:
            s = A.frame_norms(executed) / cfg.eps
            self.clamped += int(np.sum(s > A.max_scaled_norm(cfg.beta)))
            frames = A.accumulate(self.history[-1], executed, self.template, cfg.eps, cfg.beta, cfg.leak, strict=False)
        if self.record:
            self.steps.append({"c": self.c, "audio_window": window, "audio_features": features,
                               "states": self.history.copy(), "observation": obs, "noise": noise,
                               "actions": sample, "frames": frames})
        self.history = np.concatenate([self.history, frames])[-cfg.n_obs:]
        self.c += cfg.n_act
        self.step_index += 1
        return frames


def run_stream(runtime: PolicyRuntime, audio: np.ndarray, steps: int | None = None,
               noise: Callable[[int, tuple], np.ndarray] | None = None, record: bool = False,
               n_frames: int | None = None, noise_scale: float | None = None) -> StreamResult:
    """Animate a whole clip: T = ceil(len * fps / sr) frames, x^0 = template, then policy steps
    until x^{T-1} exists; audio past the end is silence."""
    audio = np.asarray(audio, np.float32)
    if audio.ndim != 1:
        raise ValueError(f"audio must be mono (S,), got shape {audio.shape}")
    if not np.all(np.isfinite(audio)):
        raise ValueError("audio contains NaN or infinite samples")
    cfg = runtime.cfg
    t = n_frames or frames_for_samples(cfg, len(audio))
    loop = PolicyStream(runtime, steps=steps, noise=noise, record=record, noise_scale=noise_scale)
    out = [loop.template[None]]
    for _ in range(policy_steps(cfg, t)):
        out.append(loop.step(audio))
    frames = np.concatenate(out)[:t]
    return StreamResult(frames=frames, clamped_actions=loop.clamped, steps=loop.steps)


class TorchRuntime:
    """The PyTorch model behind the runtime interface (evaluation, golden vectors)."""

    def __init__(self, model):
        import torch

        self.torch = torch
        self.model = model.eval()
        self.cfg = model.cfg
        self.template = model.template.cpu().numpy()

    def encode_audio(self, window):
        with self.torch.no_grad():
            return self.model.encode_audio(self.torch.from_numpy(window[None])).numpy()[0]

    def observe(self, states, features):
        t = self.torch
        with t.no_grad():
            return self.model.observe(t.from_numpy(states[None]), t.from_numpy(features[None])).numpy()[0]

    def predict_noise(self, noisy, step, obs):
        t = self.torch
        with t.no_grad():
            return self.model.predict_noise(t.from_numpy(noisy[None]), t.tensor([step]), t.from_numpy(obs[None])).numpy()[0]

    def predict_clean(self, noisy, step, obs):
        t = self.torch
        with t.no_grad():
            return self.model.predict_clean(t.from_numpy(noisy[None]), t.tensor([step]), t.from_numpy(obs[None])).numpy()[0]
