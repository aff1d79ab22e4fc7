"""Odd and hostile audio files, generated here, through `facepolicy animate`: each ends in a
specific error (the file, the defect, what to do) with exit code 2 and no traceback, or plays;
what a header claims is checked before anything is decoded or resampled."""
import os
import struct
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from facepolicy.cli import main
from facepolicy.contract.audio_io import AudioError, read_audio
from facepolicy.template import SHIPPED_TEMPLATE

ROOT = Path(__file__).resolve().parents[2]


def wav(path: Path, data, rate=16000, subtype="PCM_16") -> Path:
    sf.write(path, data, rate, subtype=subtype)
    return path


def claim_rate(path: Path, rate: int) -> Path:
    """Rewrite a WAV header's sample rate (and byte rate) in place."""
    b = bytearray(path.read_bytes())
    assert b[12:16] == b"fmt "
    block_align = struct.unpack("<H", b[32:34])[0]
    b[24:28] = struct.pack("<I", rate)
    b[28:32] = struct.pack("<I", (rate * block_align) & 0xFFFFFFFF)
    path.write_bytes(bytes(b))
    return path


def speechlike(seconds=1.0, rate=16000):
    t = np.arange(int(seconds * rate)) / rate
    return (0.3 * np.sin(2 * np.pi * 180 * t) * (0.5 + 0.5 * np.sin(2 * np.pi * 3 * t))).astype(np.float32)


def build(tmp_path: Path, case: str) -> Path:
    p = tmp_path / "in.wav"
    if case == "rate 1e9":
        return claim_rate(wav(p, speechlike()), 1_000_000_000)
    if case == "rate 1 Hz, 400 KB":
        return claim_rate(wav(p, np.zeros(200_000, np.float32)), 1)
    if case == "rate 100 Hz":
        return claim_rate(wav(p, speechlike()), 100)
    if case == "empty file":
        p.write_bytes(b"")
        return p
    if case == "header only":
        return wav(p, np.zeros(0, np.float32))
    if case == "NaN":
        x = speechlike()
        x[100:200] = np.nan
        return wav(p, x, subtype="FLOAT")
    if case == "Inf":
        x = speechlike()
        x[5000] = np.inf
        return wav(p, x, subtype="FLOAT")
    if case == "float x1000":
        return wav(p, 1000 * speechlike(), subtype="FLOAT")
    if case == "one channel of 3 far over":
        x = speechlike()
        y = x.copy()
        y[8000] = 50.0
        return wav(p, np.stack([x, y, x], 1), subtype="FLOAT")
    if case == "33 channels":
        return wav(p, np.zeros((16000, 33), np.float32))
    if case == "not audio":
        p.write_bytes(b"RIFF\x10\x00\x00\x00WAVEjunk" + os.urandom(4000))
        return p
    if case == "text":
        p = tmp_path / "in.mp3"
        p.write_text("this is not audio at all\n" * 100)
        return p
    if case == "too long":
        return wav(p, np.zeros(4000 * 601, np.float32), rate=4000, subtype="PCM_U8")  # 601 s, 2.4 MB
    if case == "too short":
        return wav(p, np.zeros(800, np.float32))
    raise KeyError(case)


CASES = {
    "rate 1e9": r"in\.wav: the header claims a sample rate of 1e\+09 Hz, not a real audio rate \(4000 to 384000 Hz\); "
                r"the header is damaged: re-encode the file",
    "rate 1 Hz, 400 KB": r"in\.wav: the header claims a sample rate of 1 Hz, not a real audio rate",
    "rate 100 Hz": r"in\.wav: the header claims a sample rate of 100 Hz",
    "empty file": r"in\.wav: empty file \(0 bytes\); record or export it again",
    "header only": r"in\.wav: no audio samples in the file",
    "NaN": r"in\.wav: contains NaN or infinite samples: the file is damaged; re-encode it",
    "Inf": r"in\.wav: contains NaN or infinite samples",
    "float x1000": r"in\.wav: samples far beyond full scale \(±1\): they reach 299\.9, more than 4; .* normalise it",
    "one channel of 3 far over": r"in\.wav: samples far beyond full scale \(±1\): they reach 50, more than 4",
    "33 channels": r"in\.wav: 33 channels, at most 32 are read; mix it down to mono",
    "not audio": r"in\.wav: not a readable audio file \(.*\); convert it to WAV, FLAC or OGG",
    "text": r"in\.mp3: not a readable audio file \(.*\); convert it to WAV, FLAC or OGG",
    "too long": r"in\.wav: 601 s of audio; at most 600 s per call: split the file",
    "too short": r"in\.wav: 0\.050 s of audio; at least 0\.1 s is needed",
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_audio_is_a_specific_error_with_exit_code_2(tmp_path, case, capsys):
    audio = build(tmp_path, case)
    out = tmp_path / "out.npz"
    code = main(["animate", str(audio), "-o", str(out), "--model", str(SHIPPED_TEMPLATE), "--threads", "1"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(f"animate: {audio}: "), err
    import re

    assert re.search(CASES[case], err), err
    assert "Traceback" not in err and not out.exists()


@pytest.mark.parametrize("case", ["rate 1 Hz, 400 KB", "too long", "33 channels"])
def test_the_header_is_checked_before_decoding_or_resampling(tmp_path, case):
    audio = build(tmp_path, case)
    tracemalloc.start()
    try:
        with pytest.raises(AudioError):
            read_audio(audio, 16000)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 8 << 20, f"{peak} bytes allocated"  # the 1 Hz file would ask for 11.9 GiB resampled


def test_the_cli_in_a_subprocess_exits_2_without_a_traceback(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    for case in ("rate 1e9", "not audio"):
        audio = build(tmp_path, case)
        proc = subprocess.run([sys.executable, "-m", "facepolicy.cli", "animate", str(audio), "-o",
                               str(tmp_path / "out.npz"), "--model", str(SHIPPED_TEMPLATE)],
                              capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr and f"animate: {audio}: " in proc.stderr


def test_bad_arguments_and_output_are_messages(tmp_path, capsys):
    audio = wav(tmp_path / "ok.wav", speechlike(0.5))
    for argv, pattern in (
        (["-o", str(tmp_path / "out.txt")], "the output must be a .npz file"),
        (["-o", str(tmp_path / "o.npz"), "--ddim-steps", "0"], "--ddim-steps 0: give at least 1"),
        (["-o", str(tmp_path / "o.npz"), "--initial-noise-scale", "nan"], "--initial-noise-scale nan: give a value in"),
        (["-o", str(tmp_path / "o.npz"), "--model", str(tmp_path / "nowhere")], "manifest.json: missing"),
    ):
        assert main(["animate", str(audio), *argv]) == 2
        err = capsys.readouterr().err
        assert pattern in err and "Traceback" not in err, err


def test_odd_but_valid_audio_still_plays(tmp_path, capsys):
    """Stereo at 48 kHz, 8-bit at 8 kHz, loud float: mixed down, resampled, clipped, animated."""
    x = speechlike(0.5, 48000)
    for name, path in (("stereo48k", wav(tmp_path / "s.wav", np.stack([x, -x], 1), 48000)),
                       ("u8 8k", wav(tmp_path / "u.wav", speechlike(0.5, 8000), 8000, "PCM_U8")),
                       ("float x3", wav(tmp_path / "f.wav", 3 * speechlike(0.5), 16000, "FLOAT"))):
        audio = read_audio(path, 16000)
        assert abs(len(audio) - 8000) <= 2 and np.abs(audio).max() <= 1.0, name
    out = tmp_path / "out.npz"
    assert main(["animate", str(tmp_path / "u.wav"), "-o", str(out), "--model", str(SHIPPED_TEMPLATE),
                 "--threads", "1"]) == 0
    assert np.load(out)["vertices"].shape[0] == 15
