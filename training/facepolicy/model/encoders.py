"""Perception: the audio encoder (raw samples -> per-frame features), the vertex-state encoder, and
the GRU that fuses them into the observation the denoiser is conditioned on."""
from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


def mel_filterbank(sample_rate: int, n_fft: int, n_mels: int, f_min: float = 20.0, f_max: float | None = None) -> np.ndarray:
    """(n_mels, n_fft // 2 + 1) triangular filters on the HTK mel scale, Slaney-normalised."""
    f_max = f_max or sample_rate / 2
    mel = lambda f: 2595.0 * np.log10(1.0 + f / 700.0)  # noqa: E731
    hz = lambda m: 700.0 * (10 ** (m / 2595.0) - 1.0)  # noqa: E731
    edges = hz(np.linspace(mel(f_min), mel(f_max), n_mels + 2))
    freqs = np.linspace(0, sample_rate / 2, n_fft // 2 + 1)
    lower = (freqs[None, :] - edges[:-2, None]) / (edges[1:-1, None] - edges[:-2, None])
    upper = (edges[2:, None] - freqs[None, :]) / (edges[2:, None] - edges[1:-1, None])
    fb = np.maximum(0.0, np.minimum(lower, upper))
    fb *= (2.0 / (edges[2:] - edges[:-2]))[:, None]
    return fb.astype(np.float32)


class LogMel(nn.Module):
    """Log-mel spectrogram as plain convolutions (a windowed DFT as Conv1d weights), so that it
    exports to any ONNX runtime without STFT support. Frames are not centred: frame m covers
    samples [m*hop, m*hop + n_fft)."""

    def __init__(self, sample_rate: int, n_fft: int, hop: int, n_mels: int):
        super().__init__()
        n = n_fft
        bins = n // 2 + 1
        t = np.arange(n)
        window = 0.5 - 0.5 * np.cos(2 * np.pi * t / n)  # periodic Hann
        k = np.arange(bins)[:, None]
        cos = np.cos(2 * np.pi * k * t / n) * window
        sin = -np.sin(2 * np.pi * k * t / n) * window
        self.register_buffer("dft", torch.tensor(np.concatenate([cos, sin])[:, None, :], dtype=torch.float32))
        self.register_buffer("mel", torch.tensor(mel_filterbank(sample_rate, n, n_mels)))
        self.hop = hop
        self.bins = bins

    def forward(self, audio: torch.Tensor) -> torch.Tensor:  # (B, S) -> (B, n_mels, M)
        spec = F.conv1d(audio.unsqueeze(1), self.dft, stride=self.hop)
        power = spec[:, :self.bins] ** 2 + spec[:, self.bins:] ** 2
        mel = torch.einsum("fk,bkm->bfm", self.mel, power)
        # Fixed offset and scale: no per-window normalisation, so silence stays silence.
        return (torch.log(mel + 1e-6) + 5.0) / 4.0


def interpolation_matrix(src_positions: np.ndarray, n_src: int) -> np.ndarray:
    """(len(src_positions), n_src): linear interpolation of a sequence at fractional indices."""
    p = np.clip(src_positions, 0, n_src - 1)
    lo = np.floor(p).astype(int)
    hi = np.minimum(lo + 1, n_src - 1)
    w = p - lo
    m = np.zeros((len(p), n_src), np.float32)
    m[np.arange(len(p)), lo] += 1 - w
    m[np.arange(len(p)), hi] += w
    return m


class DilatedBlock(nn.Module):
    """Residual dilated conv. Normalised over channels per time step, never over time: a feature
    must not depend on what else happens to fall in the window (silence must not be rescaled
    into speech by a quiet window)."""

    def __init__(self, channels: int, dilation: int):
        super().__init__()
        self.conv = nn.Conv1d(channels, channels, 3, padding=dilation, dilation=dilation)
        self.norm = nn.LayerNorm(channels)

    def forward(self, x):
        y = self.norm(self.conv(x).transpose(1, 2)).transpose(1, 2)
        return x + F.gelu(y)


class AudioEncoder(nn.Module):
    """Raw 16 kHz samples of one policy step's window -> one feature per horizon frame.
    Log-mel (100 fps) -> convs (stride 2 to 50 fps; the default dilations see ~+-150 ms) ->
    linear interpolation to the frame centres -> linear projection.

    window: samples per input; positions: (H,) where each output feature is centred, in samples
    from the window start (contract.windows.feature_positions)."""

    def __init__(self, window: int, positions: np.ndarray, out_dim: int, sample_rate: int = 16000,
                 n_fft: int = 400, hop: int = 160, n_mels: int = 64, channels: int = 128,
                 dilations: tuple[int, ...] = (1, 2, 4, 1)):
        super().__init__()
        c = channels
        self.logmel = LogMel(sample_rate, n_fft, hop, n_mels)
        self.conv_in = nn.Conv1d(n_mels, c, 3, padding=1)
        self.down = nn.Conv1d(c, c, 3, stride=2, padding=1)
        self.blocks = nn.Sequential(*[DilatedBlock(c, d) for d in dilations])
        mel_frames = 1 + (window - n_fft) // hop
        n_down = (mel_frames - 1) // 2 + 1
        # Mel frame m is centred at sample m*hop + n_fft/2; after the stride-2 conv, index j sits at m = 2j.
        pos = (positions - n_fft / 2) / hop / 2
        self.register_buffer("to_frames", torch.tensor(interpolation_matrix(pos, n_down)))
        self.proj = nn.Linear(c, out_dim)

    def forward(self, audio: torch.Tensor) -> torch.Tensor:  # (B, W) -> (B, H, audio_dim)
        return self.from_logmel(self.logmel(audio))

    def from_logmel(self, x: torch.Tensor) -> torch.Tensor:  # (B, n_mels, M) -> (B, H, audio_dim)
        x = F.gelu(self.conv_in(x))
        x = F.gelu(self.down(x))
        x = self.blocks(x)
        x = torch.einsum("hm,bcm->bhc", self.to_frames, x)
        return self.proj(x)


class HubertAudioEncoder(nn.Module):
    """The paper's encoder: a pretrained HuBERT (transformers' HubertModel) from a local folder,
    behind the same boundary as AudioEncoder (raw window in, one feature per horizon frame out).
    HuBERT's conv front end has a 400-sample receptive field and a stride of 320 samples, so its
    frame j is centred at sample 320 j + 200; features are interpolated to the frame centres."""

    RECEPTIVE, STRIDE = 400, 320

    def __init__(self, folder: str, window: int, positions: np.ndarray, out_dim: int, frozen: bool = True):
        super().__init__()
        from pathlib import Path

        from transformers import HubertModel

        folder = Path(folder)
        if not (folder / "config.json").is_file():
            raise FileNotFoundError(f"{folder}: no HuBERT model here (config.json missing); HuBERT weights are "
                                    "never downloaded: put a transformers HubertModel folder there")
        self.hubert = HubertModel.from_pretrained(str(folder), local_files_only=True)
        self.hubert.config.apply_spec_augment = False  # the window is short; no time masking
        if frozen:
            self.hubert.requires_grad_(False)
        n_frames = (window - self.RECEPTIVE) // self.STRIDE + 1
        pos = (positions - self.RECEPTIVE / 2) / self.STRIDE
        self.register_buffer("to_frames", torch.tensor(interpolation_matrix(pos, n_frames)))
        self.proj = nn.Linear(self.hubert.config.hidden_size, out_dim)
        self.frozen = frozen

    def forward(self, audio: torch.Tensor) -> torch.Tensor:  # (B, W) -> (B, H, audio_dim)
        if self.frozen:
            self.hubert.eval()  # no dropout in a frozen encoder, also while the rest trains
        hidden = self.hubert(audio).last_hidden_state  # (B, M, hidden)
        return self.proj(torch.einsum("hm,bmc->bhc", self.to_frames, hidden))


class WhisperAudioEncoder(nn.Module):
    """Whisper tiny.en's pretrained encoder (whisper.py) behind the same boundary: it reads exactly
    the step's window (positions 0..n-1, as in training), its 50 fps frame j is centred at sample
    320 j; features are interpolated to the frame centres and projected. Frozen by default: then
    only the projection (and everything after it) trains. int8: round its weights to the int8
    grid they are exported on (model/rounding.py)."""

    def __init__(self, window: int, positions: np.ndarray, out_dim: int, frozen: bool = True, int8: bool = False):
        super().__init__()
        from .whisper import FRAME_STRIDE, WIDTH, WhisperEncoder

        self.whisper = WhisperEncoder(window).load_ctranslate2()
        if int8:
            from .rounding import round_weights_to_int8

            round_weights_to_int8(self.whisper)
        self.frozen = frozen
        if self.frozen:
            self.whisper.requires_grad_(False)
        pos = positions / FRAME_STRIDE
        self.register_buffer("to_frames", torch.tensor(interpolation_matrix(pos, self.whisper.n_frames)))
        self.proj = nn.Linear(WIDTH, out_dim)

    def forward(self, audio: torch.Tensor) -> torch.Tensor:  # (B, W) -> (B, H, audio_dim)
        if self.frozen:
            self.whisper.eval()
            with torch.no_grad():  # no activations kept for a backward pass that never reaches it
                hidden = self.whisper(audio)
        else:
            hidden = self.whisper(audio)
        return self.proj(torch.einsum("hm,bmc->bhc", self.to_frames, hidden))


class StateEncoder(nn.Module):
    """The paper's lightweight vertex encoder: linear (per frame) -> temporal conv -> max-pool.
    The last frame's features are kept beside the pooled ones: the next action starts from it."""

    def __init__(self, template: torch.Tensor, dim: int, scale: float):
        """template (V, 3): states enter as (x - template) * scale."""
        super().__init__()
        self.register_buffer("template", template.reshape(1, 1, -1).float())
        self.scale = scale
        self.linear = nn.Linear(template.numel(), dim)
        self.conv = nn.Conv1d(dim, dim, 3, padding=1)

    def forward(self, states: torch.Tensor) -> torch.Tensor:  # (B, N_obs, V, 3) -> (B, 2*state_dim)
        b, n = states.shape[:2]
        x = (states.reshape(b, n, -1) - self.template) * self.scale
        x = F.mish(self.linear(x)).transpose(1, 2)
        x = F.mish(self.conv(x))
        return torch.cat([x.amax(dim=2), x[:, :, -1]], dim=1)


class Perception(nn.Module):
    """States + audio features -> observation (B, H, obs_dim): every horizon frame's audio feature
    next to the state summary, through a bidirectional GRU and LayerNorm: obs_dim = 2 * gru_hidden."""

    def __init__(self, template: torch.Tensor, audio_dim: int, state_dim: int, gru_hidden: int, state_scale: float):
        super().__init__()
        self.state = StateEncoder(template, state_dim, state_scale)
        self.gru = nn.GRU(audio_dim + 2 * state_dim, gru_hidden, batch_first=True, bidirectional=True)
        self.norm = nn.LayerNorm(2 * gru_hidden)

    def forward(self, states: torch.Tensor, audio_features: torch.Tensor) -> torch.Tensor:
        s = self.state(states)
        x = torch.cat([audio_features, s.unsqueeze(1).expand(-1, audio_features.shape[1], -1)], dim=2)
        out, _ = self.gru(x)
        return self.norm(out)
