"""The acoustic model: 16 kHz audio -> log-mel (25 ms window, 10 ms hop) -> per-utterance
mean/variance normalisation -> two 1-D convolutions -> one bidirectional GRU -> class logits
per 10 ms frame. About 0.35 M parameters; the front end is inside the module, so training and
alignment compute features the same way."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from .classes import N_CLASSES

SAMPLE_RATE = 16000


@dataclass(frozen=True)
class ModelConfig:
    n_mels: int = 40
    win: int = 400  # 25 ms
    hop: int = 160  # 10 ms
    channels: int = 128
    kernel: int = 5
    hidden: int = 128
    dropout: float = 0.1
    n_classes: int = N_CLASSES

    def to_dict(self) -> dict:
        return asdict(self)


def mel_filterbank(n_mels: int, n_fft: int, sample_rate: int, fmin: float = 60.0, fmax: float | None = None) -> np.ndarray:
    """(n_mels, n_fft//2+1) triangular filters on the HTK mel scale."""
    fmax = fmax or sample_rate / 2
    mel = lambda f: 2595.0 * np.log10(1.0 + f / 700.0)  # noqa: E731
    hz = lambda m: 700.0 * (10 ** (m / 2595.0) - 1.0)  # noqa: E731
    edges = hz(np.linspace(mel(fmin), mel(fmax), n_mels + 2))
    freqs = np.linspace(0, sample_rate / 2, n_fft // 2 + 1)
    fb = np.zeros((n_mels, len(freqs)))
    for i in range(n_mels):
        lo, mid, hi = edges[i], edges[i + 1], edges[i + 2]
        fb[i] = np.clip(np.minimum((freqs - lo) / (mid - lo), (hi - freqs) / (hi - mid)), 0, None)
    return fb.astype(np.float32)


class FrameClassifier(nn.Module):
    def __init__(self, config: ModelConfig = ModelConfig()):
        super().__init__()
        self.config = c = config
        self.register_buffer("window", torch.hann_window(c.win), persistent=False)
        self.register_buffer("fbank", torch.from_numpy(mel_filterbank(c.n_mels, c.win, SAMPLE_RATE)), persistent=False)
        pad = c.kernel // 2
        self.conv = nn.Sequential(
            nn.Conv1d(c.n_mels, c.channels, c.kernel, padding=pad), nn.GELU(), nn.Dropout(c.dropout),
            nn.Conv1d(c.channels, c.channels, c.kernel, padding=pad), nn.GELU(), nn.Dropout(c.dropout),
        )
        # Two one-way GRUs instead of a packed bidirectional one: packing made CPU backward passes
        # ten times slower here. The backward GRU reads each utterance reversed within its length.
        self.gru_fwd = nn.GRU(c.channels, c.hidden, batch_first=True)
        self.gru_bwd = nn.GRU(c.channels, c.hidden, batch_first=True)
        self.out = nn.Sequential(nn.Dropout(c.dropout), nn.Linear(2 * c.hidden, c.n_classes))

    def n_frames(self, samples: int) -> int:
        return max(1, -(-samples // self.config.hop))

    def features(self, audio: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """audio (B, S) float, lengths (B,) samples -> normalised log-mel (B, T, n_mels), frame t
        centred on [t*hop, (t+1)*hop). Padded frames are zero."""
        c = self.config
        T = self.n_frames(audio.shape[1])
        left = (c.win - c.hop) // 2
        right = (T - 1) * c.hop + c.win - left - audio.shape[1]
        x = torch.nn.functional.pad(audio, (left, max(0, right)))
        spec = torch.stft(x, c.win, c.hop, window=self.window, center=False, return_complex=True)[..., :T]
        power = spec.real**2 + spec.imag**2  # (B, F, T)
        logmel = torch.log(self.fbank @ power + 1e-8).transpose(1, 2)  # (B, T, M)
        frames = torch.clamp((lengths + c.hop - 1) // c.hop, min=1)
        mask = (torch.arange(T, device=audio.device)[None, :] < frames[:, None]).unsqueeze(-1).float()
        n = mask.sum(1, keepdim=True)
        mean = (logmel * mask).sum(1, keepdim=True) / n
        var = (((logmel - mean) ** 2) * mask).sum(1, keepdim=True) / n
        return (logmel - mean) / torch.sqrt(var + 1e-3) * mask

    def forward(self, audio: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """audio (B, S), lengths (B,) samples -> logits (B, T, n_classes)."""
        x = self.features(audio, lengths)  # (B, T, M)
        x = self.conv(x.transpose(1, 2)).transpose(1, 2)  # (B, T, C)
        T = x.shape[1]
        frames = torch.clamp((lengths + self.config.hop - 1) // self.config.hop, min=1)
        t = torch.arange(T, device=x.device)[None, :]
        rev = torch.where(t < frames[:, None], frames[:, None] - 1 - t, t)  # (B, T) reversal inside each length
        gather = rev.unsqueeze(-1).expand(-1, -1, x.shape[2])
        fwd, _ = self.gru_fwd(x)
        bwd, _ = self.gru_bwd(torch.gather(x, 1, gather))
        bwd = torch.gather(bwd, 1, rev.unsqueeze(-1).expand(-1, -1, bwd.shape[2]))
        return self.out(torch.cat([fwd, bwd], dim=-1))


def prepare_audio(audio: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    """float32 audio peak-normalised to 0.5 (the features are level-normalised anyway; this keeps
    the log floor at the same place for quiet and loud files), with a -80 dB dither so digital
    silence is not log(0)."""
    x = np.asarray(audio, np.float32)
    x = x / max(float(np.abs(x).max()) if x.size else 0.0, 1e-6) * 0.5
    rng = rng if rng is not None else np.random.default_rng(0)
    return (x + 1e-4 * rng.standard_normal(len(x))).astype(np.float32)
