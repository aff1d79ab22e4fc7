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
    from facepolicy.contract.runtimes import OnnxRuntime

    return OnnxRuntime(MODEL, threads=1)


def speech(seconds: float, tmp_path, sample_rate: int) -> np.ndarray:
    if shutil.which("espeak-ng") is None:
        pytest.skip("espeak-ng not installed")
    from facepolicy.contract.audio_io import read_audio

    wav = tmp_path / "speech.wav"
    subprocess.run(["espeak-ng", "-v", "en-us", "-s", "150", "-w", str(wav), TEXT * 8], check=True)
    audio = read_audio(wav, sample_rate)
    n = int(seconds * sample_rate)
    assert len(audio) >= n, "the text is too short for the requested duration"
    return audio[:n]


def test_minute_of_speech_then_silence_returns_to_rest(tmp_path):
    rt = trained_model()
    from facepolicy.contract.stream import run_stream

    sr, fps = rt.contract.sample_rate, int(rt.contract.fps)
    rng = np.random.default_rng(0)
    lead, talk, tail, noisy = 3, 60, 5, 5
    audio = np.concatenate([np.zeros(lead * sr), speech(talk, tmp_path, sr), np.zeros(tail * sr),
                            0.003 * rng.standard_normal(noisy * sr)]).astype(np.float32)  # ~ -50 dBFS hiss
    res = run_stream(rt, audio)
    assert res.clamped_actions == 0 and np.all(np.isfinite(res.frames))
    lip = np.asarray(json.loads((MODEL / "manifest.json").read_text())["regions"]["lip"])
    f = res.frames[:, lip]
    # The pose the model holds before any speech, 1 s before it: the model hears 0.42 s ahead
    # (audio_right plus the executed frames' place in the horizon), so the last frames before the
    # speech already open towards it, as a face does.
    rest = f[(lead - 1) * fps]
    motion = np.abs(np.diff(f, axis=0)).max(axis=(1, 2))  # per-frame movement of the fastest lip vertex
    away = np.abs(f - rest).max(axis=(1, 2))  # distance of the lips from that resting pose
    speaking = slice(lead * fps, (lead + talk) * fps)
    silent = slice((lead + talk + 1) * fps, (lead + talk + tail) * fps)  # after 1 s to settle
    hiss = slice((lead + talk + tail) * fps, len(f))
    # The mouth moves with the speech ...
    assert np.percentile(away[speaking], 50) > 2e-3 and np.percentile(motion[speaking], 95) > 1.5e-3
    # ... without drifting: the last 20 s look like the first 20 s.
    assert away[(lead + talk - 20) * fps:(lead + talk) * fps].mean() < 1.3 * away[lead * fps:(lead + 20) * fps].mean()
    # In silence and in hiss the lips go back towards the resting pose and nearly stop moving.
    # (Measured for the first release of the shipped model: speech p50 3.7 mm away / p95 3.2 mm per frame; silence
    # 1.8 mm / 0.5 mm: a small residual wander, see docs/results.md. The third release, trained with
    # silence padding, holds the lips 0.7 mm from the template in the silence and 1.0 mm in the hiss.)
    for part in (silent, hiss):
        assert np.percentile(away[part], 50) < 0.6 * np.percentile(away[speaking], 50)
        assert away[part].max() < 0.5 * np.percentile(away[speaking], 95)
        assert np.percentile(motion[part], 95) < 0.35 * np.percentile(motion[speaking], 95)
