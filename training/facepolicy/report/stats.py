"""Spread of the report's numbers, so that a difference in the table is a real one.

Two sources of chance: which test sequences were drawn (a bootstrap over sequences) and which
training run one got (several seeds, for the variants that have them). A variant's cell is the
mean over seeds and sequences with a 95 % bootstrap interval over sequences of the seed-averaged
per-sequence values. A difference to the full model counts as real only if both hold:
  - the paired bootstrap interval of the per-sequence difference excludes 0, and
  - it is larger than training-seed noise: |Δ| > 2 · sd_seed(full) · sqrt(1/S_full + 1/S_variant),
    with sd_seed the standard deviation of the full model's per-seed means.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BOOTSTRAP_RESAMPLES = 2000
LEVEL = 0.95


def bootstrap_ci(x: np.ndarray, rng: np.random.Generator, resamples: int = BOOTSTRAP_RESAMPLES,
                 level: float = LEVEL) -> tuple[float, float]:
    """Percentile interval of the mean of x (sequences resampled with replacement)."""
    x = np.asarray(x, np.float64)
    if x.ndim != 1 or len(x) == 0 or not np.all(np.isfinite(x)):
        raise ValueError(f"bootstrap needs a non-empty finite 1-D sample, got shape {x.shape}")
    idx = rng.integers(0, len(x), size=(resamples, len(x)))
    means = x[idx].mean(axis=1)
    a = (1 - level) / 2
    return float(np.quantile(means, a)), float(np.quantile(means, 1 - a))


@dataclass
class Summary:
    mean: float
    lo: float
    hi: float
    seed_sd: float | None  # sd over seeds of the per-seed means (None with one seed)
    seeds: int
    sequences: int


def summarize(values: np.ndarray, rng: np.random.Generator) -> Summary:
    """values (seeds, sequences) of one metric."""
    v = np.asarray(values, np.float64)
    if v.ndim != 2:
        raise ValueError(f"expected (seeds, sequences), got {v.shape}")
    per_seq = v.mean(axis=0)
    lo, hi = bootstrap_ci(per_seq, rng)
    sd = float(v.mean(axis=1).std(ddof=1)) if v.shape[0] > 1 else None
    return Summary(float(v.mean()), lo, hi, sd, v.shape[0], v.shape[1])


@dataclass
class Difference:
    delta: float  # variant - reference, mean over sequences
    lo: float
    hi: float
    seed_noise: float | None  # the |Δ| that training-seed noise alone could give
    real: bool


def compare(variant: np.ndarray, reference: np.ndarray, rng: np.random.Generator) -> Difference:
    """Paired comparison on the same sequences; both (seeds, sequences)."""
    a, b = np.asarray(variant, np.float64), np.asarray(reference, np.float64)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"paired comparison needs the same sequences: {a.shape[1]} != {b.shape[1]}")
    d = a.mean(axis=0) - b.mean(axis=0)
    lo, hi = bootstrap_ci(d, rng)
    noise = None
    if b.shape[0] > 1:
        sd = float(b.mean(axis=1).std(ddof=1))
        noise = 2.0 * sd * float(np.sqrt(1.0 / b.shape[0] + 1.0 / a.shape[0]))
    real = (lo > 0 or hi < 0) and (noise is None or abs(float(d.mean())) > noise)
    return Difference(float(d.mean()), lo, hi, noise, bool(real))
