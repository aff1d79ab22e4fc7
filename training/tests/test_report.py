"""`facepolicy report` end to end on a micro configuration: every variant trains, is evaluated
and appears in the table with finite numbers; the figures are drawn; a rerun reuses the finished
runs and reproduces the report; a run folder made with other settings is refused."""
import json
import re

import numpy as np
import pytest

pytest.importorskip("torch")

from facepolicy.cli import main
from facepolicy.report.runner import RunMismatch
from facepolicy.report.variants import all_variants

MICRO = {"audio_channels": 16, "audio_dim": 16, "state_dim": 16, "gru_hidden": 16, "action_proj": 8,
         "down_dims": [16, 16], "n_groups": 4, "cond_dim": 16, "step_embed_dim": 16, "train_timesteps": 20,
         "ddim_steps": 2}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from facepolicy.corpus.generate import generate

    root = tmp_path_factory.mktemp("corpus") / "tiny"
    generate(root, "tiny", seed=0, workers=1, progress=False)
    return root


def argv(root, runs, out, cfg, steps=2):
    return ["report", "--data", str(root), "--runs", str(runs), "--out", str(out), "--steps", str(steps),
            "--batch-size", "4", "--pool", "4", "--eval-sequences", "2", "--fit-sequences", "2", "--seeds", "2",
            "--model-config", str(cfg)]


@pytest.fixture(scope="module")
def report(tiny, tmp_path_factory):
    base = tmp_path_factory.mktemp("report")
    cfg = base / "micro.json"
    cfg.write_text(json.dumps(MICRO))
    runs, out = base / "runs", base / "out"
    assert main(argv(tiny, runs, out, cfg)) == 0
    return tiny, runs, out, cfg


def table_rows(text):
    return {line.split(" | ")[0].lstrip("| ").strip(): line for line in text.splitlines() if line.startswith("| ")}


def test_every_variant_has_a_row_of_finite_numbers(report):
    _, _, out, _ = report
    text = (out / "quality.md").read_text()
    rows = table_rows(text.split("## Differences to the full model")[0])  # the two tables of values
    summary = json.loads((out / "summary.json").read_text())["results"]
    for v in all_variants(100):
        assert summary[v.slug]["status"] == "ok", (v.slug, summary[v.slug])
        for m in ("mve", "lve", "fdd", "ufve", "lip_jerk", "mouth_r"):
            assert np.isfinite(summary[v.slug][m]), (v.slug, m)
        row = next(line for label, line in rows.items() if label.startswith(v.label))
        numbers = re.findall(r"-?\d+(?:\.\d+)?(?:e[-+]\d+)?", row.split(" | ", 1)[1])
        assert len(numbers) >= 18 and "nan" not in row.lower(), row  # 6 metrics x (mean, low, high)
    # The seeded variants carry their seed spread, the others only the bootstrap interval.
    assert " sd " in rows[next(k for k in rows if k.startswith("3DFacePolicy (full"))]
    assert " sd " not in rows[next(k for k in rows if k.startswith("w/o L_rec"))]
    # A model that never moves its face is measurably worse than the ground truth's motion: the
    # static template's lip jerk is exactly 0 and its mouth track follows nothing.
    assert summary["static"]["lip_jerk"] == 0 and summary["static"]["mouth_r"] == 0
    assert summary["jaw"]["mouth_r"] > 0.3  # loudness does follow the mouth
    assert "Where the claims hold" in text and "stream = offline" in text


def test_figures_exist_and_are_pictures(report):
    import matplotlib.image as mpimg

    _, _, out, _ = report
    text = (out / "quality.md").read_text()
    for name in ("trajectories", "mouth-opening", "contact-sheet"):
        path = out / f"{name}.png"
        assert f"]({name}.png)" in text
        img = mpimg.imread(path)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 400
        assert img[..., :3].std() > 0.05, f"{name}.png is blank"


def test_streaming_equals_offline_for_every_trained_variant(report):
    _, runs, _, _ = report
    evals = [json.loads(p.read_text()) for p in runs.glob("*-s*/eval.json")]
    assert len(evals) == 16  # 3 seeded variants x 2 seeds + 10 single-run variants
    assert all(e["stream_vs_offline_max_abs_m"] == 0.0 for e in evals)


def test_rerun_reuses_runs_and_reproduces_the_report(report):
    root, runs, out, cfg = report
    stamps = {p: p.stat().st_mtime_ns for p in runs.glob("*/last.pt")}
    before = (out / "quality.md").read_text()
    assert main(argv(root, runs, out, cfg)) == 0
    assert {p: p.stat().st_mtime_ns for p in runs.glob("*/last.pt")} == stamps
    assert (out / "quality.md").read_text() == before


def test_a_run_folder_of_other_settings_is_refused(report):
    root, runs, out, cfg = report
    with pytest.raises(RunMismatch, match=r"steps: 2 -> 3"):
        main(argv(root, runs, out, cfg, steps=3) + ["--variants", "full"])


def test_the_shipped_row_is_sampled_as_the_shipped_manifest_samples(report):
    from facepolicy.contract.manifest import Contract, read_manifest
    from facepolicy.template import SHIPPED_TEMPLATE

    tiny, runs, out, cfg = report
    shipped = Contract.from_manifest(read_manifest(SHIPPED_TEMPLATE))
    checkpoint = runs / "full-s0" / "last.pt"
    assert main(argv(tiny, runs, out, cfg) + ["--variants", "static", "--shipped", str(checkpoint)]) == 0
    row = table_rows((out / "quality.md").read_text())
    label = next(k for k in row if k.startswith("shipped default model"))
    assert f"K = {shipped.ddim_steps}" in label and f"s = {shipped.initial_noise_scale:g}" in label
    info = json.loads(next(runs.glob("shipped*/eval.json")).read_text())
    assert json.dumps(info).count(f'"ddim_steps": {shipped.ddim_steps}') >= 1
