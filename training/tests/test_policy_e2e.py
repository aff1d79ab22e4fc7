"""End to end on the tiny generated corpus, through the `facepolicy` command: train a few steps,
export, evaluate, animate a file."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

pytest.importorskip("torch")

from facepolicy.cli import main  # noqa: E402

SMALL = dict(audio_channels=32, audio_dim=16, state_dim=16, gru_hidden=16, action_proj=16, down_dims=(32, 32),
             n_groups=4, cond_dim=32, step_embed_dim=16, train_timesteps=20, ddim_steps=2)
TINY = Path(__file__).resolve().parents[2] / "data" / "corpus-tiny"


def generate_tiny(out: Path) -> Path:
    """The tiny corpus through the CLI. The speech engines are part of the setup
    (scripts/setup.sh): a failed generation fails the tests, it is not a skip."""
    proc = subprocess.run([sys.executable, "-m", "facepolicy.cli", "corpus", "--out", str(out), "--size", "tiny"],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.fail(f"`facepolicy corpus --size tiny` failed (exit {proc.returncode}); run scripts/setup.sh for "
                    f"the speech engines. Its stderr ends:\n{proc.stderr[-1500:]}", pytrace=False)
    return out


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    if (TINY / "manifest.json").is_file():
        return TINY
    return generate_tiny(tmp_path_factory.mktemp("corpus") / "tiny")


def test_a_failed_corpus_generation_fails_the_tests(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        return subprocess.CompletedProcess(args, 1, "", "EngineUnavailable: espeak-ng is not installed")
    monkeypatch.setattr(subprocess, "run", broken)
    with pytest.raises(pytest.fail.Exception, match=r"failed .exit 1.(.|\n)*espeak-ng is not installed"):
        generate_tiny(tmp_path / "tiny")


def test_train_export_eval_animate(corpus, tmp_path, capsys):
    cfg = tmp_path / "small.json"
    cfg.write_text(json.dumps(SMALL))
    run = tmp_path / "run"
    assert main(["train", "--data", str(corpus), "--out", str(run), "--config", str(cfg), "--steps", "12",
                 "--batch-size", "4", "--pool", "4", "--refresh", "1", "--threads", "1", "--val-every", "6",
                 "--ckpt-every", "6"]) == 0
    model = tmp_path / "model"
    assert main(["export", str(run / "last.pt"), "--out", str(model), "--template", str(corpus / "template")]) == 0
    manifest = json.loads((model / "manifest.json").read_text())
    assert manifest["trained"] is True and manifest["scheduler"]["ddim_steps"] == 2 and manifest["training"]["steps"] == 12
    result = tmp_path / "eval.json"
    assert main(["eval", "--model", str(model), "--data", str(corpus), "--split", "test", "--limit", "1",
                 "--fit-sequences", "3", "--threads", "1", "--json", str(result)]) == 0
    numbers = json.loads(result.read_text())["results"]
    assert set(numbers) == {"3DFacePolicy (model), K=2", "static template", "loudness → jawOpen"}
    assert all(np.isfinite(r["mve"]) and r["mve"] > 0 for r in numbers.values())
    assert "| static template |" in capsys.readouterr().out

    wav = next((corpus / "wav").rglob("*.wav"))
    audio, sr = sf.read(wav, dtype="float32")
    stereo = tmp_path / "stereo48k.wav"
    from scipy.signal import resample_poly

    a48 = resample_poly(audio, 3, 1)
    sf.write(stereo, np.stack([a48, a48], 1), sr * 3)
    out = tmp_path / "anim.npz"
    assert main(["animate", str(stereo), "-o", str(out), "--model", str(model), "--threads", "1"]) == 0
    z = np.load(out)
    frames = int(np.ceil(len(audio) * 30 / sr - 1e-9))
    assert z["vertices"].shape == (frames, manifest["vertex_count"], 3)
    assert np.all(np.isfinite(z["vertices"])) and float(z["fps"]) == 30.0
    capsys.readouterr()
    assert main(["animate", str(tmp_path / "nope.wav"), "-o", str(out), "--model", str(model)]) == 2
    assert "nope.wav: no such file" in capsys.readouterr().err
