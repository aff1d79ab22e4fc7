"""Training examples: one policy step cut from a sequence with exactly the runtime's windowing
(contract/windows.py), and a pool of augmented sequences that batches are drawn from (augmenting a
sequence costs more than a training step, so each augmented copy serves several batches)."""
from __future__ import annotations

import numpy as np

from ..contract import actions as A
from ..model.config import ModelConfig
from ..contract.windows import audio_window, first_horizon_frame, padded_states


def make_example(cfg: ModelConfig, template: np.ndarray, audio: np.ndarray, vertices: np.ndarray,
                 visemes: np.ndarray | None, c: int) -> dict[str, np.ndarray]:
    """The training example of the policy step at current frame c (see contract/windows.py)."""
    n0 = first_horizon_frame(cfg, c)
    # x^{n_0} .. x^{n_0 + H}: the observed history, then the states the horizon's actions reach.
    states = padded_states(vertices, template, n0, cfg.horizon + 1)
    if cfg.representation == "vertex":  # ablation: the horizon's states themselves, as offsets
        acts = ((states[1:] - template) * cfg.eps).astype(np.float32)
    else:
        acts = A.actions_from_vertices(states, template, cfg.eps, cfg.beta, cfg.leak)
    frames = np.arange(n0, n0 + cfg.horizon) + 1  # action a^n produces the mouth shape of frame n+1
    if visemes is None:
        vis = np.full(cfg.horizon, -1, np.int64)
    else:
        vis = np.where((frames >= 0) & (frames < len(visemes)), visemes[np.clip(frames, 0, len(visemes) - 1)], 0)
    return {
        "audio": audio_window(cfg, audio, c),
        "states": states[:cfg.n_obs],
        "start": states[0],
        "targets": states[1:],
        "actions": acts.reshape(cfg.horizon, -1),
        "visemes": vis.astype(np.int64),
    }


def augmented_loader(ds, silence_pad: float, augment_share: float):
    """load(seq_id, rng) for a SequencePool: a dataset sequence, padded with silence (the face at
    rest there) for a `silence_pad` share of draws and microphone-augmented for `augment_share`."""
    from ..datasets import augment, pad_with_silence

    def load(seq_id, r):
        seq = ds[seq_id]
        if silence_pad > 0 and r.random() < silence_pad:  # no draw when off: old recipes replay exactly
            seq = pad_with_silence(seq, r, ds.template, sample_rate=ds.sample_rate, fps=ds.fps)
        return augment(seq, r) if r.random() < augment_share else seq

    return load


class SequencePool:
    """A fixed number of (augmented) sequences; `refresh` swaps a few for new draws."""

    def __init__(self, load, ids: list[str], size: int, rng: np.random.Generator, weights: np.ndarray | None = None):
        if not ids:
            raise ValueError("no training sequences: the split is empty")
        self.load, self.ids, self.rng, self.weights = load, ids, rng, weights
        self.items = [self._draw() for _ in range(min(size, max(len(ids), 1) * 4))]

    def _draw(self):
        # Uniform draws use integers(), as they always did, so that unmixed recipes replay exactly.
        i = self.rng.integers(len(self.ids)) if self.weights is None else self.rng.choice(len(self.ids), p=self.weights)
        return self.load(self.ids[int(i)], self.rng)

    def refresh(self, count: int) -> None:
        for _ in range(count):
            self.items[int(self.rng.integers(len(self.items)))] = self._draw()

    def batch(self, cfg: ModelConfig, template: np.ndarray, batch_size: int) -> dict[str, np.ndarray]:
        examples = []
        for _ in range(batch_size):
            seq = self.items[int(self.rng.integers(len(self.items)))]
            t = seq.vertices.shape[0]
            c = 0 if cfg.whole_sequence else int(self.rng.integers(0, max(t - 1, 1)))
            examples.append(make_example(cfg, template, seq.audio, seq.vertices, seq.viseme_ids, c))
        return {k: np.stack([e[k] for e in examples]) for k in examples[0]}


def step_draws(ds, split: str, n_steps: int, rng: np.random.Generator, silence_pad: float, augment: float,
               batch: int = 32):
    """Batches of (sequence, current frame c) for `n_steps` policy steps of `split`, drawn as
    training draws them (an augmented pool, a few sequences swapped per batch): what a frozen
    model's graphs see when a probe or a student encoder learns from them."""
    weights = ds.draw_weights(split) if hasattr(ds, "draw_weights") else None
    pool = SequencePool(augmented_loader(ds, silence_pad, augment), ds.ids(split), 256, rng, weights)
    for start in range(0, n_steps, batch):
        pool.refresh(4)
        draws = []
        for _ in range(min(batch, n_steps - start)):
            seq = pool.items[int(rng.integers(len(pool.items)))]
            draws.append((seq, int(rng.integers(0, max(len(seq.vertices) - 1, 1)))))
        yield draws
