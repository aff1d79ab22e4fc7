"""Training: the loss goes down, runs resume, a NaN stops the run keeping the last good
checkpoint, a checkpoint of another config is refused by name, and the DDP path runs (gloo, CPU)."""
import json
import socket
from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from facepolicy.training import train as T  # noqa: E402
from facepolicy.training.config import TrainConfig  # noqa: E402
from facepolicy.model.checkpoint import CheckpointError, load_model, read_checkpoint  # noqa: E402
from synthetic_dataset import SyntheticDataset  # noqa: E402

SMALL = dict(audio_channels=32, audio_dim=16, state_dim=16, gru_hidden=16, action_proj=16, down_dims=(32, 32),
             n_groups=4, cond_dim=32, step_embed_dim=16, train_timesteps=20, ddim_steps=2)


@pytest.fixture(scope="module")
def dataset(template):
    return SyntheticDataset(template, n_train=6, n_val=2, n_test=1)


def make_args(tmp_path, out, **kw):
    """The TrainConfig of a small, quick run in `out`; kw: other TrainConfig fields, config: model overrides."""
    small = dict(batch_size=4, threads=1, pool=6, refresh=1, log_every=5, val_every=10, ckpt_every=10, warmup=5, lr=2e-3)
    return TrainConfig(data="unused", out=str(out), model={**SMALL, **kw.pop("config", {})}, **{**small, **kw})


def rows(out, kind):
    return [r for r in map(json.loads, (out / "metrics.jsonl").read_text().splitlines()) if r["kind"] == kind]


def test_training_lowers_validation_loss_and_resumes(dataset, tmp_path):
    out = tmp_path / "run"
    assert T.train(dataset, make_args(tmp_path, out, steps=80, stop_after=30)) == 0
    assert read_checkpoint(out / "last.pt")["step"] == 30
    assert T.train(dataset, make_args(tmp_path, out, steps=80, resume=True)) == 0
    state = read_checkpoint(out / "last.pt")
    assert state["step"] == 80 and state["total_steps"] == 80
    val = rows(out, "val")
    assert [r["step"] for r in val] == [0, 10, 20, 30, 40, 50, 60, 70, 80]
    assert val[-1]["total"] < 0.75 * val[0]["total"]
    assert val[-1]["viseme"] < 0.2 * val[0]["viseme"]
    assert (out / "loss.png").stat().st_size > 1000
    model = load_model(out / "last.pt")
    assert model.cfg.down_dims == (32, 32)


def test_existing_run_needs_resume_and_matching_config(dataset, tmp_path):
    out = tmp_path / "run"
    assert T.train(dataset, make_args(tmp_path, out, steps=5)) == 0
    with pytest.raises(CheckpointError, match="--resume"):
        T.train(dataset, make_args(tmp_path, out, steps=5))
    with pytest.raises(CheckpointError, match=r"gru_hidden: 16 != 24"):
        T.train(dataset, make_args(tmp_path, out, steps=5, resume=True, config={"gru_hidden": 24}))


def test_init_starts_a_new_schedule_from_a_finished_runs_weights(dataset, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    assert T.train(dataset, make_args(tmp_path, first, steps=30)) == 0
    assert T.train(dataset, make_args(tmp_path, second, steps=10, init=str(first / "last.pt"))) == 0
    state = read_checkpoint(second / "last.pt")
    assert state["step"] == 10 and state["total_steps"] == 10
    # It starts where the first run ended, not from fresh weights.
    assert rows(second, "val")[0]["total"] < 0.9 * rows(first, "val")[0]["total"]
    with pytest.raises(CheckpointError, match=r"gru_hidden: 16 != 24"):
        T.train(dataset, make_args(tmp_path, tmp_path / "third", steps=5, init=str(first / "last.pt"),
                                   config={"gru_hidden": 24}))


class PoisonedDataset:
    """Returns NaN vertices once it has served `after` training sequences."""

    def __init__(self, base, after):
        self.base, self.after, self.served = base, after, 0
        for k in ("fps", "sample_rate", "template", "lip", "upper_face"):
            setattr(self, k, getattr(base, k))

    def ids(self, split):
        return self.base.ids(split)

    def __getitem__(self, sid):
        seq = self.base[sid]
        if not sid.startswith("train"):
            return seq
        self.served += 1
        if self.served > self.after:
            return replace(seq, vertices=np.full_like(seq.vertices, np.nan))
        return seq


def test_nan_loss_stops_and_keeps_last_good_checkpoint(dataset, tmp_path, capsys):
    out = tmp_path / "run"
    # The pool starts with 6 sequences and swaps 1 per batch (up to 4 batches are prepared ahead):
    # NaN reaches a batch between steps ~10 and ~21, after the checkpoints of steps 5 and 10.
    poisoned = PoisonedDataset(dataset, after=6 + 15)
    code = T.train(poisoned, make_args(tmp_path, out, steps=200, augment=0.0, state_noise=0.0, ckpt_every=5))
    assert code == 1
    assert "non-finite loss" in capsys.readouterr().out
    state = read_checkpoint(out / "last.pt")
    assert 0 < state["step"] < 200
    assert all(torch.isfinite(v).all() for v in state["model"].values() if v.is_floating_point())


def test_ddp_path_single_process_gloo(dataset, tmp_path, monkeypatch):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    for k, v in {"WORLD_SIZE": "1", "RANK": "0", "LOCAL_RANK": "0", "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port)}.items():
        monkeypatch.setenv(k, v)
    out = tmp_path / "ddp"
    assert T.train(dataset, make_args(tmp_path, out, steps=10, device="cpu")) == 0
    assert read_checkpoint(out / "last.pt")["step"] == 10


def test_minutes_budget_ends_on_training_time(dataset, tmp_path):
    out = tmp_path / "budget"
    assert T.train(dataset, make_args(tmp_path, out, minutes=0.05, steps=100000, log_every=1, warmup=1)) == 0
    state = read_checkpoint(out / "last.pt")
    assert state["trained_s"] >= 3.0 and state["budget_s"] == pytest.approx(3.0)
    assert 0 < state["step"] < 100000  # ended by the budget, not by --steps


def test_lr_schedule_warms_up_then_follows_progress():
    assert T.lr_at(0, 0.0, 1e-4, 1e-6, warmup=10) == pytest.approx(1e-5)
    assert T.lr_at(10, 0.0, 1e-4, 1e-6, warmup=10) == pytest.approx(1e-4)
    assert T.lr_at(500, 0.5, 1e-4, 1e-6, warmup=10) == pytest.approx(0.5 * (1e-4 + 1e-6))
    assert T.lr_at(900, 1.0, 1e-4, 1e-6, warmup=10) == pytest.approx(1e-6)
    assert T.lr_at(900, 1.7, 1e-4, 1e-6, warmup=10) == pytest.approx(1e-6)  # past the budget: stays at the floor
