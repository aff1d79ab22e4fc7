"""The reference streaming loop: indexing, audio windows, frame counts, no drift on long input,
and the audio-file front end of `facepolicy animate`."""
import argparse
import math

import numpy as np
import pytest
import soundfile as sf

from facepolicy.contract import actions as A
from facepolicy.contract.audio_io import AudioError, read_audio
from facepolicy.model.config import ModelConfig
from facepolicy.contract.ddim import alphas_cumprod
from facepolicy.contract.manifest import Contract
from facepolicy.contract.stream import PolicyStream, run_stream

V = 6
CFG = ModelConfig(vertex_count=V, train_timesteps=50, ddim_steps=5)


class ScriptedRuntime:
    """Predicts the noise that makes DDIM land exactly on `clean(step, window, history)`, so the
    loop's output is known in closed form."""

    def __init__(self, clean, cfg=CFG):
        self.cfg, self.clean, self.contract = cfg, clean, Contract.from_config(cfg)
        self.template = np.zeros((cfg.vertex_count, 3), np.float32)
        self.acp = alphas_cumprod(cfg.train_timesteps)
        self.windows, self.histories = [], []

    def encode_audio(self, window):
        self.windows.append(window.copy())
        return np.zeros((self.cfg.horizon, 4), np.float32)

    def observe(self, states, features):
        self.histories.append(states.copy())
        return np.zeros((self.cfg.horizon, 4), np.float32)

    def predict_noise(self, noisy, t, obs):
        a = np.float32(self.acp[t])
        x0 = self.clean(len(self.windows) - 1, self.windows[-1], self.histories[-1]).reshape(noisy.shape)
        return ((noisy - np.sqrt(a) * x0) / np.sqrt(np.float32(1) - a)).astype(np.float32)


def row_marked_actions(step, window, history):
    """Horizon row h moves vertex 0 along x by (h + 1) * 0.1 mm (plus the leak's pull)."""
    x0 = np.zeros((CFG.horizon, V, 3), np.float32)
    x0[:, 0, 0] = (np.arange(CFG.horizon) + 1) * 1e-4
    return A.scale(x0, CFG.eps, CFG.beta)


def test_executes_rows_n_obs_minus_1_to_n_obs_minus_1_plus_n_act_and_closes_the_loop():
    rt = ScriptedRuntime(row_marked_actions)
    audio = np.zeros(CFG.sample_rate, np.float32)  # 1 s -> 30 frames -> 4 steps
    res = run_stream(rt, audio, noise=lambda i, shape: np.random.default_rng(i).standard_normal(shape, dtype=np.float32))
    assert res.frames.shape == (30, V, 3)
    assert np.all(res.frames[0] == 0)  # x^0 is the template
    # Replay by hand: rows 7..14 are executed, accumulated with the leak.
    x, expected = 0.0, [0.0]
    for _ in range(4):
        for h in range(7, 15):
            x = (1 - CFG.leak) * x + (h + 1) * 1e-4
            expected.append(x)
    np.testing.assert_allclose(res.frames[:, 0, 0], expected[:30], rtol=1e-4)
    assert np.all(res.frames[:, 1:] == 0)
    # The first step observes N_obs copies of the template; the next one the frames just made.
    assert len(rt.histories) == 4 and np.all(rt.histories[0] == 0)
    np.testing.assert_allclose(rt.histories[1], res.frames[1:9], atol=1e-7)


class ZeroNoiseRuntime(ScriptedRuntime):
    """Predicts no noise at all, so DDIM's result is its starting sample rescaled: what comes out
    shows exactly what went in."""

    def predict_noise(self, noisy, t, obs):
        return np.zeros_like(noisy)


def test_initial_noise_scale_sets_the_starting_sample_and_defaults_to_the_config():
    audio = np.zeros(CFG.sample_rate // 2, np.float32)
    z = lambda i, shape: 1e-3 * np.random.default_rng(i).standard_normal(shape, dtype=np.float32)  # noqa: E731
    half_z = lambda i, shape: 0.5 * z(i, shape)  # noqa: E731
    scaled = run_stream(ZeroNoiseRuntime(None), audio, noise=z, initial_noise_scale=0.5).frames
    by_hand = run_stream(ZeroNoiseRuntime(None), audio, noise=half_z, initial_noise_scale=1.0).frames
    np.testing.assert_array_equal(scaled, by_hand)
    assert np.abs(scaled[1:]).max() > 0
    half_cfg = ModelConfig(vertex_count=V, train_timesteps=50, ddim_steps=5, initial_noise_scale=0.5)
    np.testing.assert_array_equal(run_stream(ZeroNoiseRuntime(None, half_cfg), audio, noise=z).frames, scaled)
    with pytest.raises(ValueError, match="initial_noise_scale must be in"):
        ModelConfig(initial_noise_scale=0.0)


def test_audio_window_follows_the_convention():
    rt = ScriptedRuntime(row_marked_actions)
    audio = (np.arange(20000) + 1).astype(np.float32)  # sample i holds i + 1; zeros mean "outside"
    loop = PolicyStream(rt, noise=lambda i, shape: np.zeros(shape, np.float32))
    for _ in range(3):
        loop.step(audio)
    spf = CFG.sample_rate / CFG.fps
    for k, window in enumerate(rt.windows):
        c = 8 * k
        start = math.floor((c - 7) * spf + 0.5) - CFG.audio_left
        idx = np.arange(start, start + CFG.audio_window)
        want = np.where((idx >= 0) & (idx < len(audio)), idx + 1, 0).astype(np.float32)
        np.testing.assert_array_equal(window, want)
    assert rt.windows[0][: -start if (start := math.floor(-7 * spf + 0.5) - CFG.audio_left) < 0 else 0].max() == 0


@pytest.mark.parametrize("seconds,frames", [(0.1, 3), (1.0, 30), (2.51, 76)])
def test_frame_count_is_ceil_of_duration_times_fps(seconds, frames):
    rt = ScriptedRuntime(lambda *a: np.zeros((CFG.horizon, V, 3), np.float32))
    res = run_stream(rt, np.zeros(int(round(seconds * CFG.sample_rate)), np.float32))
    assert res.frames.shape[0] == frames


def energy_driven_errors(step, window, history):
    """A deliberately bad model: random motion while there is sound, none in silence."""
    rng = np.random.default_rng(step)
    loud = float(np.sqrt(np.mean(window**2))) > 1e-3
    d = rng.standard_normal((CFG.horizon, V, 3)).astype(np.float32) * (2e-4 if loud else 0.0)
    d[:, :, 0] += 1e-4 if loud else 0.0  # a systematic bias, the worst case for drift
    return A.scale(d, CFG.eps, CFG.beta)


def test_a_minute_of_sound_then_silence_returns_to_rest_without_drift():
    sr = CFG.sample_rate
    rng = np.random.default_rng(0)
    audio = np.concatenate([0.1 * rng.standard_normal(60 * sr), np.zeros(5 * sr)]).astype(np.float32)
    res = run_stream(ScriptedRuntime(energy_driven_errors), audio)
    offsets = np.abs(res.frames).max(axis=(1, 2))
    # Bounded during speech: a bias b per frame settles at b / leak and white errors of std s at
    # s / sqrt(2 leak) (a stable AR(1) process); neither grows with time.
    bound = 1e-4 / CFG.leak + 5 * 2e-4 / math.sqrt(2 * CFG.leak)
    assert offsets[: 60 * 30].max() < bound
    assert offsets[30 * 30: 60 * 30].max() < 1.3 * offsets[: 30 * 30].max()
    # Back at rest within the 5 s of silence (time constant 1 / leak frames): under 0.1 mm.
    assert offsets[-1] < 1e-4 and offsets[-1] < 0.02 * offsets[: 60 * 30].max()
    # Without the leak the same errors accumulate: the mechanism is what prevents drift.
    no_leak = ModelConfig(vertex_count=V, train_timesteps=50, ddim_steps=5, leak=0.0)
    drift = run_stream(ScriptedRuntime(energy_driven_errors, no_leak), audio).frames
    assert np.abs(drift[-1]).max() > 10 * offsets[: 60 * 30].max()


def test_bad_audio_is_refused():
    rt = ScriptedRuntime(row_marked_actions)
    with pytest.raises(ValueError, match="mono"):
        run_stream(rt, np.zeros((100, 2), np.float32))
    with pytest.raises(ValueError, match="NaN"):
        run_stream(rt, np.full(1600, np.nan, np.float32))


def test_read_audio_mixes_down_resamples_and_checks_length(tmp_path):
    sr = 44100
    t = np.arange(int(0.5 * sr)) / sr
    stereo = np.stack([np.sin(2 * np.pi * 440 * t), np.sin(2 * np.pi * 440 * t)], axis=1) * 1.5  # clipped
    sf.write(tmp_path / "a.flac", stereo, sr)
    audio = read_audio(tmp_path / "a.flac", 16000)
    assert audio.dtype == np.float32 and audio.ndim == 1 and abs(len(audio) - 8000) <= 1
    assert np.abs(audio).max() <= 1.0
    sf.write(tmp_path / "short.wav", np.zeros(800), 16000)  # 0.05 s
    with pytest.raises(AudioError, match="at least 0.1 s"):
        read_audio(tmp_path / "short.wav", 16000)
    (tmp_path / "junk.wav").write_bytes(b"RIFF not really a wav")
    with pytest.raises(AudioError, match="junk.wav"):
        read_audio(tmp_path / "junk.wav", 16000)
    with pytest.raises(AudioError, match="no such file"):
        read_audio(tmp_path / "missing.wav", 16000)


def test_read_audio_other_formats_through_ffmpeg(tmp_path):
    import shutil
    import subprocess

    if shutil.which("ffmpeg") is None:
        pytest.skip("ffmpeg not installed")
    sf.write(tmp_path / "a.wav", (0.3 * np.sin(np.arange(8000) / 5)).astype(np.float32), 8000)
    subprocess.run(["ffmpeg", "-v", "error", "-i", str(tmp_path / "a.wav"), str(tmp_path / "a.mp3")], check=True)
    audio = read_audio(tmp_path / "a.mp3", 16000)
    assert 15000 < len(audio) < 18000
