"""Streaming vs offline: feeding audio in blocks as it arrives (the browser's microphone and file
loop) gives exactly the frames of inference over the whole clip, on the same noise, for the full
model and the ablations that change the loop's decoding."""
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from facepolicy.model.config import ModelConfig
from facepolicy.model.face_policy import FacePolicy
from facepolicy.contract.runtimes import TorchRuntime
from facepolicy.contract.stream import PolicyStream, gaussian_noise, run_stream
from facepolicy.report.streaming import run_incremental, stream_offline_difference

SMALL = dict(vertex_count=40, audio_channels=16, audio_dim=16, state_dim=16, gru_hidden=16, action_proj=8,
             down_dims=(16, 16), n_groups=4, cond_dim=16, step_embed_dim=16, train_timesteps=20, ddim_steps=3)


def runtime(**overrides):
    torch.manual_seed(0)
    cfg = ModelConfig(**{**SMALL, **overrides})
    template = np.random.default_rng(1).standard_normal((cfg.vertex_count, 3)).astype(np.float32) * 0.05
    model = FacePolicy(cfg, template)
    with torch.no_grad():  # an untrained U-Net predicts exactly no motion; make it move with the audio
        model.denoiser.out_proj.weight.normal_(0, 0.3)
    return TorchRuntime(model)


def speech(seconds=1.7, seed=0):
    rng = np.random.default_rng(seed)
    n = int(seconds * 16000)
    env = (np.sin(np.arange(n) / 16000 * 2 * np.pi * 3) > 0).astype(np.float32)
    return (0.2 * env * rng.standard_normal(n)).astype(np.float32)


@pytest.mark.parametrize("overrides", [{}, {"representation": "vertex"}, {"decoder": "regression"},
                                       {"horizon": 8, "n_obs": 4, "n_act": 4}])
@pytest.mark.parametrize("block", [128, 1001, 16000])
def test_streaming_in_blocks_equals_offline_on_the_same_noise(overrides, block):
    rt = runtime(**overrides)
    audio = speech()
    streamed = run_incremental(rt, audio, block, gaussian_noise(5))
    offline = run_stream(rt, audio, noise=gaussian_noise(5)).frames
    assert streamed.shape == offline.shape == (51, 40, 3)
    np.testing.assert_array_equal(streamed, offline)
    assert np.abs(offline - offline[0]).max() > 1e-4  # the face does move: the comparison is not trivial


def test_stepping_before_the_window_is_complete_would_be_caught():
    """The control: a loop that runs each step on whatever audio has arrived (not waiting for the
    look-ahead) gives other frames, so the equality above is a real check of the scheduling."""
    rt = runtime()
    audio = speech()
    offline = run_stream(rt, audio, noise=gaussian_noise(5)).frames
    loop = PolicyStream(rt, noise=gaussian_noise(5))
    early = [loop.template[None]]
    spf = 16000 / 30
    while len(early) * 8 < len(offline) + 8:
        arrived = int((loop.c + 8) * spf)  # the audio up to the frames being made, no look-ahead
        early.append(loop.step(audio[:arrived]))
    early = np.concatenate(early)[: len(offline)]
    assert np.abs(early - offline).max() > 1e-6
    assert stream_offline_difference(rt, audio, noise_seed=5, block=128) == 0.0


def test_different_noise_gives_different_frames_but_regression_ignores_noise():
    audio = speech()
    rt = runtime()
    a, b = (run_stream(rt, audio, noise=gaussian_noise(s)).frames for s in (1, 2))
    assert np.abs(a - b).max() > 1e-6
    reg = runtime(decoder="regression")
    a, b = (run_stream(reg, audio, noise=gaussian_noise(s)).frames for s in (1, 2))
    np.testing.assert_array_equal(a, b)
