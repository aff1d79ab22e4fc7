"""The shipped model (models/default) on long input: a minute of speech between silences. The
face must move with the speech, must not drift, and must come back to the same resting pose in
silence and in background noise. Skipped while models/default is an untrained export."""
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

MODEL = Path(__file__).resolve().parents[2] / "models" / "default"
TEXT = ("The quick brown fox jumps over the lazy dog. Peter picked a peck of pickled peppers. "
        "Bob bought a big blue map of the moon. She sells sea shells by the sea shore. ")


def trained_model():
    m = MODEL / "manifest.json"
    if not m.is_file() or not json.loads(m.read_text()).get("trained"):
        pytest.skip("models/default is not a trained export")
    from facepolicy.policy.package import OnnxRuntime

    return OnnxRuntime(MODEL, threads=1)


def speech(seconds: float, tmp_path, sample_rate: int) -> np.ndarray:
    if shutil.which("espeak-ng") is None:
        pytest.skip("espeak-ng not installed")
    from facepolicy.policy.audio_io import read_audio

    wav = tmp_path / "speech.wav"
    subprocess.run(["espeak-ng", "-v", "en-us", "-s", "150", "-w", str(wav), TEXT * 8], check=True)
    audio = read_audio(wav, sample_rate)
    n = int(seconds * sample_rate)
    assert len(audio) >= n, "the text is too short for the requested duration"
    return audio[:n]


def test_minute_of_speech_then_silence_returns_to_rest(tmp_path):
    rt = trained_model()
    from facepolicy.policy.stream import run_stream

    sr, fps = rt.cfg.sample_rate, int(rt.cfg.fps)
    rng = np.random.default_rng(0)
    lead, talk, tail, noisy = 3, 60, 5, 5
    audio = np.concatenate([np.zeros(lead * sr), speech(talk, tmp_path, sr), np.zeros(tail * sr),
                            0.003 * rng.standard_normal(noisy * sr)]).astype(np.float32)  # ~ -50 dBFS hiss
    res = run_stream(rt, audio)
    x = res.frames - rt.template
    assert res.clamped_actions == 0 and np.all(np.isfinite(x))
    lip = np.asarray(json.loads((MODEL / "manifest.json").read_text())["regions"]["lip"])
    lip_offset = np.abs(x[:, lip]).max(axis=(1, 2))
    speaking = slice(lead * fps, (lead + talk) * fps)
    # The mouth moves with the speech ...
    assert np.percentile(lip_offset[speaking], 90) - np.percentile(lip_offset[speaking], 10) > 1.5e-3
    # ... without drifting: the last 20 s look like the first 20 s.
    first, last = lip_offset[lead * fps:(lead + 20) * fps], lip_offset[(lead + talk - 20) * fps:(lead + talk) * fps]
    assert np.mean(last) < 1.5 * np.mean(first)
    # Silence: still, and at the same resting pose as before the speech.
    rest_before = res.frames[lead * fps - 1]
    rest_after = res.frames[(lead + talk + tail) * fps - 1]
    assert np.abs(rest_after - rest_before).max() < 1.5e-3
    still = np.abs(np.diff(res.frames[(lead + talk + tail - 1) * fps:(lead + talk + tail) * fps], axis=0)).max()
    assert still < 2e-4
    # Background hiss does not open the mouth.
    hiss = res.frames[(lead + talk + tail) * fps:]
    assert np.abs(hiss - rest_before).max() < 2e-3
