"""Evaluation: metrics, baselines, `facepolicy eval`, the real-voice check and the speed benchmark."""
