"""The reference streaming loop: the exact algorithm the browser runs (docs/model-contract.md
spells it out line by line). Audio in, N_act frames out per policy step, closed loop on the
generated vertex states. Backend-agnostic: a runtime provides the three graphs and the contract
(runtimes.py: onnxruntime sessions for exported models, the PyTorch module during evaluation)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from . import actions as A
from .articulation import articulate_frames
from .closure import ClosureRange, guide_frames
from .ddim import ddim_sample
from .manifest import Contract
from .windows import audio_window, executed_rows, frames_for_samples, policy_steps


class PolicyRuntime(Protocol):
    contract: Contract
    template: np.ndarray  # (V, 3)

    def encode_audio(self, window: np.ndarray) -> np.ndarray: ...  # (W,) -> (H, audio_dim)

    def observe(self, states: np.ndarray, features: np.ndarray) -> np.ndarray: ...  # (N_obs,V,3),(H,A) -> (H,obs)

    def predict_noise(self, noisy: np.ndarray, t: int, obs: np.ndarray) -> np.ndarray: ...  # (H,C) -> (H,C)

    # Only where contract.closure is set (closure guidance, closure.py):
    # closure(features) (H, A) -> (H,) probabilities; closure_pose (V, 4).
    # Only where contract.articulation is set (articulation.py): articulation_weights (V,).


@dataclass
class StreamResult:
    frames: np.ndarray  # (T, V, 3): x^0 .. x^{T-1}
    clamped_actions: int = 0  # actions outside the inverse's domain (clamped; a sign of a broken model)
    steps: list[dict] = field(default_factory=list)  # per-step intermediates when recorded


Noise = Callable[[int, tuple], np.ndarray]  # (step index, shape) -> standard-normal float32


def gaussian_noise(seed: int) -> Noise:
    rng = np.random.default_rng(seed)
    return lambda step, shape: rng.standard_normal(shape, dtype=np.float32)


MODEL_CLOSURE = "model"  # closure guidance as the model declares it (none if it has none)


class PolicyStream:
    """Incremental form of the loop: feed audio as it arrives, collect frames as they are made.
    ddim_steps and initial_noise_scale default to the contract's (the manifest's scheduler);
    closure: the model's guidance (MODEL_CLOSURE), None for none, or another ClosureRange."""

    def __init__(self, runtime: PolicyRuntime, ddim_steps: int | None = None, noise: Noise | None = None,
                 record: bool = False, initial_noise_scale: float | None = None,
                 closure: ClosureRange | str | None = MODEL_CLOSURE):
        self.rt, self.contract = runtime, runtime.contract
        c = self.contract
        self.closure = c.closure if closure == MODEL_CLOSURE else closure
        if self.closure is not None and c.closure is None:
            raise ValueError("closure guidance asked for, but this model has no closure detector "
                             "(export it with --closure-guidance)")
        self.ddim_steps = ddim_steps or c.ddim_steps
        self.initial_noise_scale = c.initial_noise_scale if initial_noise_scale is None else initial_noise_scale
        self.timesteps = c.timesteps_for(self.ddim_steps)
        self.noise = noise or gaussian_noise(0)
        self.record = record
        self.template = np.asarray(runtime.template, np.float32)
        # The state history starts as N_obs copies of the neutral template: x^{-N_obs+1} .. x^0.
        self.history = np.repeat(self.template[None], c.n_obs, axis=0)
        self.c = 0  # current frame: the newest state in the history is x^c
        self.step_index = 0
        self.clamped = 0
        self.steps: list[dict] = []

    def sample(self, obs: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """DDIM from the scaled noise to clean actions (H, C), on the contract's schedule."""
        c = self.contract
        return ddim_sample(lambda x, t: self.rt.predict_noise(x, t, obs), noise * np.float32(self.initial_noise_scale),
                           self.timesteps, c.alphas_cumprod, c.final_alphas_cumprod)

    def step(self, audio: np.ndarray) -> np.ndarray:
        """One policy step on the full audio buffer known so far (zeros beyond it): N_act frames."""
        c, rt = self.contract, self.rt
        window = audio_window(c, audio, self.c)
        features = rt.encode_audio(window)
        obs = rt.observe(self.history, features)
        shape = (c.horizon, c.action_channels)
        noise = np.asarray(self.noise(self.step_index, shape), np.float32).reshape(shape)
        if c.decoder == "regression":  # ablation (report): one deterministic call, no noise
            noise = np.zeros(shape, np.float32)
            sample = rt.predict_clean(noise, 0, obs)
        else:
            sample = self.sample(obs, noise)
        executed = sample[executed_rows(c)].reshape(c.n_act, c.vertex_count, 3)
        if c.representation == "vertex":  # ablation (report): the sample is the offsets themselves
            frames = (self.template + executed / np.float32(c.eps)).astype(np.float32)
        else:
            s = A.frame_norms(executed) / c.eps
            self.clamped += int(np.sum(s > A.max_scaled_norm(c.beta)))
            frames = A.accumulate(self.history[-1], executed, self.template, c.eps, c.beta, c.leak, strict=False)
        closure = None
        if self.closure is not None:
            closure = np.asarray(rt.closure(features), np.float32)
            frames = guide_frames(frames, closure[executed_rows(c)], rt.closure_pose, self.closure.lo, self.closure.hi)
        states = self.history
        # The history keeps the loop's own frames; the articulation gain shapes only what is emitted.
        self.history = np.concatenate([self.history, frames])[-c.n_obs:]
        if c.articulation is not None and c.articulation.gain != 1.0:
            frames = articulate_frames(frames, self.template, rt.articulation_weights, c.articulation.gain,
                                       c.articulation.dead_zone)
        if self.record:
            self.steps.append({"c": self.c, "audio_window": window, "audio_features": features,
                               "states": states.copy(), "observation": obs, "noise": noise,
                               "actions": sample, "frames": frames,
                               **({"closure": closure} if closure is not None else {})})
        self.c += c.n_act
        self.step_index += 1
        return frames


def add_sampling_arguments(p) -> None:
    """--ddim-steps and --initial-noise-scale of a command that runs the loop (argparse)."""
    p.add_argument("--ddim-steps", type=int, default=None, help="DDIM steps (default: the model's)")
    p.add_argument("--initial-noise-scale", type=float, default=None,
                   help="standard deviation of DDIM's starting sample (default: the model's)")


def run_stream(runtime: PolicyRuntime, audio: np.ndarray, ddim_steps: int | None = None, noise: Noise | None = None,
               record: bool = False, n_frames: int | None = None,
               initial_noise_scale: float | None = None, closure: ClosureRange | str | None = MODEL_CLOSURE) -> StreamResult:
    """Animate a whole clip: T = ceil(len * fps / sr) frames, x^0 = template, then policy steps
    until x^{T-1} exists; audio past the end is silence."""
    audio = np.asarray(audio, np.float32)
    if audio.ndim != 1:
        raise ValueError(f"audio must be mono (S,), got shape {audio.shape}")
    if not np.all(np.isfinite(audio)):
        raise ValueError("audio contains NaN or infinite samples")
    t = n_frames or frames_for_samples(runtime.contract, len(audio))
    loop = PolicyStream(runtime, ddim_steps=ddim_steps, noise=noise, record=record,
                        initial_noise_scale=initial_noise_scale, closure=closure)
    out = [loop.template[None]]
    for _ in range(policy_steps(runtime.contract, t)):
        out.append(loop.step(audio))
    frames = np.concatenate(out)[:t]
    return StreamResult(frames=frames, clamped_actions=loop.clamped, steps=loop.steps)
