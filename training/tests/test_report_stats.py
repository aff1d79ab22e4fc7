"""The report's spread: bootstrap intervals cover the truth at their nominal rate, a real
difference is found, and neither a null difference nor one within training-seed noise is called real."""
import numpy as np
import pytest

from facepolicy.report.stats import bootstrap_ci, compare, summarize


def test_bootstrap_interval_covers_the_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(200):
        x = rng.exponential(1.0, 60)  # skewed, like per-sequence errors
        lo, hi = bootstrap_ci(x, rng, resamples=500)
        hits += lo <= 1.0 <= hi
    assert 0.88 <= hits / 200 <= 0.99


def test_bootstrap_refuses_bad_samples():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="finite"):
        bootstrap_ci(np.array([1.0, np.nan]), rng)
    with pytest.raises(ValueError, match="non-empty"):
        bootstrap_ci(np.array([]), rng)


def test_summary_of_seeds_and_sequences():
    rng = np.random.default_rng(0)
    v = np.stack([np.full(40, 1.0), np.full(40, 3.0)]) + rng.normal(0, 0.1, (2, 40))
    s = summarize(v, rng)
    assert abs(s.mean - 2.0) < 0.05 and s.lo < s.mean < s.hi and s.seeds == 2 and s.sequences == 40
    assert abs(s.seed_sd - np.sqrt(2.0)) < 0.1
    assert summarize(v[:1], rng).seed_sd is None


def test_paired_comparison_finds_a_real_shift_and_rejects_a_null_one():
    rng = np.random.default_rng(1)
    base = rng.exponential(1.0, (1, 100))  # sequences differ a lot in difficulty...
    shifted = base + 0.05 + rng.normal(0, 0.02, base.shape)  # ...but the variant is consistently worse
    d = compare(shifted, base, rng)
    assert d.real and d.lo > 0 and abs(d.delta - 0.05) < 0.01
    null = compare(base + rng.normal(0, 0.02, base.shape), base, rng)
    assert not null.real and null.lo < 0 < null.hi


def test_a_difference_within_training_seed_noise_is_not_real():
    rng = np.random.default_rng(2)
    base = rng.exponential(1.0, 100)
    # the reference's three seeds differ by about 0.1 in their means; the variant by 0.05 from their mean
    reference = np.stack([base - 0.1, base, base + 0.1])
    variant = (base + 0.05)[None]
    d = compare(variant, reference, rng)
    assert d.lo > 0  # the paired interval alone would call it real...
    assert not d.real and d.seed_noise > 0.05  # ...but one training run can differ this much by chance
