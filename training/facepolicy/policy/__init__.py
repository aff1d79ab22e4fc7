"""Kept only so that `python -m facepolicy.policy.benchmark` (tests/bench) keeps working; the code
lives in facepolicy.contract, .model, .training and .evaluate."""
