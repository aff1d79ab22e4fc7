"""`facepolicy closure-probe`: closure guidance (docs/model-contract.md 6a) for a model folder that
is already exported, with no checkpoint needed: a small probe on the model's own audio features
(its audio encoder graph, frozen; each row seen with its neighbours) learns which horizon rows
show sealed lips (/p b m/), and the
folder is written again with the probe as its closure graph, the sealed-lips pose, a schema-3
manifest and a golden run that includes the guidance. The model's three graphs are not changed.

A model exported from a checkpoint can use its own viseme head instead (`export
--closure-guidance`); the probe is for a model whose checkpoint is gone, or to compare the two."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ..animation.visemes import VISEME_ID
from ..contract.closure import GRAPH, POSE_FILE, VISEME, ClosureRange, manifest_block, sealed_lips_pose, write_pose
from ..contract.graphs import closure_graph_spec
from ..contract.windows import audio_window, first_horizon_frame

PROBE_METHOD = "probe (one hidden layer over each row and its neighbours) on the frozen audio features"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="exported model folder (its audio encoder graph gives the features)")
    p.add_argument("--data", required=True, help="corpus the probe learns from (its train split; val for the report)")
    p.add_argument("--data-mix", default=None, help="other corpora and their shares, e.g. data/corpus-real=0.3")
    p.add_argument("--out", required=True, help="model folder to write (the model with closure guidance)")
    p.add_argument("--closure-guidance", type=float, nargs=2, metavar=("FROM", "TO"), required=True,
                   help="guidance strength clamp((p - FROM) / (TO - FROM), 0, 1) written to the manifest")
    p.add_argument("--windows", type=int, default=12000, help="training windows drawn (each gives H labelled rows)")
    p.add_argument("--context", type=int, default=1, help="rows on each side the detector sees (a Conv1d's half-width)")
    p.add_argument("--hidden", type=int, default=64, help="width of the detector's hidden layer")
    p.add_argument("--val-windows", type=int, default=800)
    p.add_argument("--silence-pad", type=float, default=0.5, help="share of draws padded with silence, as in training")
    p.add_argument("--augment", type=float, default=0.8, help="share of draws microphone-augmented, as in training")
    p.add_argument("--refit", action="store_true",
                   help="the model has closure guidance already: fit its detector again on its own features "
                        "(after its audio encoder changed, e.g. by distill-encoder) and replace it")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)


def draw_rows(runtime, ds, split: str, n_windows: int, rng, silence_pad: float, augment: float,
              batch: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """(features (N, H, A), sealed (N, H) 0/1) of `n_windows` policy-step windows drawn as training
    draws them; row h is labelled with the viseme of the frame its action produces (x^{n0+h+1})."""
    from .batches import step_draws

    c = runtime.contract
    session = runtime.sessions["audio_encoder"]
    feats, labels = [], []
    for draws in step_draws(ds, split, n_windows, rng, silence_pad, augment, batch):
        windows, rows = [], []
        for seq, cf in draws:
            frames = first_horizon_frame(c, cf) + np.arange(c.horizon) + 1
            vis = seq.viseme_ids
            if vis is None:
                raise SystemExit(f"closure-probe: {seq.id} has no viseme labels; the probe needs a facepolicy corpus")
            inside = (frames >= 0) & (frames < len(vis))
            rows.append(np.where(inside, vis[np.clip(frames, 0, len(vis) - 1)], 0) == VISEME_ID[VISEME])
            windows.append(audio_window(c, seq.audio, cf))
        feats.append(session.run(None, {"audio": np.stack(windows).astype(np.float32)})[0])
        labels.append(np.stack(rows))
    return np.concatenate(feats).astype(np.float32), np.concatenate(labels).astype(np.float32)


def with_context(f: np.ndarray, k: int) -> np.ndarray:
    """(N, H, A) -> (N, H, (2k+1) A): each row beside its k neighbours on each side (zeros past the
    horizon's ends), as a Conv1d of kernel 2k+1 with zero padding sees it."""
    padded = np.pad(f, ((0, 0), (k, k), (0, 0)))
    return np.concatenate([padded[:, i:i + f.shape[1]] for i in range(2 * k + 1)], axis=-1)


class Probe:
    """The closure detector: rows in context -> hidden GELU layer -> sigmoid, fitted as dense
    layers on with_context() rows and exported as the equivalent Conv1d graph."""

    def __init__(self, audio_dim: int, context: int, hidden: int, seed: int):
        import torch

        torch.manual_seed(seed)
        self.context, self.audio_dim = context, audio_dim
        self.net = torch.nn.Sequential(torch.nn.Linear((2 * context + 1) * audio_dim, hidden), torch.nn.GELU(),
                                       torch.nn.Linear(hidden, 1))

    def fit(self, feats: np.ndarray, sealed: np.ndarray, epochs: int = 400) -> float:
        """Full-batch Adam on the binary cross-entropy (weight decay 1e-4); the final loss."""
        import torch

        x = torch.from_numpy(with_context(feats, self.context).reshape(-1, self.net[0].in_features))
        y = torch.from_numpy(sealed.reshape(-1))
        opt = torch.optim.Adam(self.net.parameters(), lr=3e-3, weight_decay=1e-4)
        for _ in range(epochs):
            opt.zero_grad()
            loss = torch.nn.functional.binary_cross_entropy_with_logits(self.net(x)[:, 0], y)
            loss.backward()
            opt.step()
        return loss.item()

    def predict(self, feats: np.ndarray) -> np.ndarray:
        import torch

        x = torch.from_numpy(with_context(feats, self.context))
        with torch.no_grad():
            return torch.sigmoid(self.net(x)[..., 0]).numpy()

    def graph_module(self):
        """The same function as a torch module on (batch, H, A) features, for the ONNX export."""
        import torch

        k, a = self.context, self.audio_dim
        first, last = self.net[0], self.net[2]
        conv1 = torch.nn.Conv1d(a, first.out_features, 2 * k + 1, padding=k)
        conv2 = torch.nn.Conv1d(first.out_features, 1, 1)
        with torch.no_grad():  # the dense weight's column block i is the kernel's tap i
            conv1.weight.copy_(first.weight.reshape(first.out_features, 2 * k + 1, a).transpose(1, 2))
            conv1.bias.copy_(first.bias)
            conv2.weight.copy_(last.weight[:, :, None])
            conv2.bias.copy_(last.bias)

        class Graph(torch.nn.Module):
            def __init__(self):
                super().__init__()
                self.conv1, self.conv2 = conv1, conv2

            def forward(self, audio_features):
                h = torch.nn.functional.gelu(self.conv1(audio_features.transpose(1, 2)))
                return torch.sigmoid(self.conv2(h)[:, 0])

        return Graph().eval()


def detection_report(p: np.ndarray, y: np.ndarray) -> dict:
    """Row-level recall and precision of p > t for a few t, and the log loss (validation rows)."""
    eps = 1e-7
    out = {"rows": int(len(y)), "sealed_rows": int(y.sum()),
           "log_loss": float(-np.mean(y * np.log(p + eps) + (1 - y) * np.log(1 - p + eps)))}
    for t in (0.3, 0.5, 0.7):
        hit = p > t
        out[f"recall_at_{t}"] = float((hit & (y > 0)).sum() / max(y.sum(), 1))
        out[f"precision_at_{t}"] = float((hit & (y > 0)).sum() / max(hit.sum(), 1))
    return out


def export_probe_graph(probe: Probe, horizon: int, path: Path) -> None:
    """closure.onnx: audio_features (batch, H, A) -> closure (batch, H)."""
    import torch

    from ..contract.graphs import OPSET

    with torch.no_grad():
        torch.onnx.export(probe.graph_module(), (torch.randn(2, horizon, probe.audio_dim),), str(path), dynamo=False,
                          opset_version=OPSET, input_names=["audio_features"], output_names=["closure"],
                          dynamic_axes={"audio_features": {0: "batch"}, "closure": {0: "batch"}})


def run(args) -> int:
    from ..contract.retrofit import at_current_schema, credit_corpora, rewrite_model_folder
    from ..contract.runtimes import OnnxRuntime
    from ..cores import passive_omp_wait
    from ..datasets import open_dataset
    from ..datasets.mixture import open_mixture
    from ..template import load_template

    passive_omp_wait()
    import torch

    torch.set_num_threads(args.threads)
    try:
        r = ClosureRange(*args.closure_guidance)
    except ValueError as exc:
        raise SystemExit(f"closure-probe: --closure-guidance: {exc}") from exc
    src, out = Path(args.model), Path(args.out)
    if src.resolve() == out.resolve():
        raise SystemExit(f"closure-probe: --out {out} is the model folder itself; write the guided model elsewhere")
    runtime = OnnxRuntime(src, threads=args.threads)
    if runtime.contract.closure is not None and not args.refit:
        raise SystemExit(f"closure-probe: {src} already has closure guidance (--refit fits its detector again)")
    if runtime.contract.closure is None and args.refit:
        raise SystemExit(f"closure-probe: --refit: {src} has no closure guidance to fit again; leave --refit out")
    ds = open_mixture(args.data, args.data_mix) if args.data_mix else open_dataset(args.data)
    if ds.template.shape != runtime.template.shape or not np.allclose(ds.template, runtime.template, atol=1e-6):
        raise SystemExit(f"closure-probe: {args.data} animates another head than {src}'s template")
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    x, y = draw_rows(runtime, ds, "train", args.windows, rng, args.silence_pad, args.augment)
    if not y.any():
        raise SystemExit(f"closure-probe: no /p b m/ frame among the {len(y)} rows drawn from {args.data}; "
                         "draw more --windows, or use a corpus with bilabials")
    probe = Probe(x.shape[-1], args.context, args.hidden, args.seed)
    train_loss = probe.fit(x, y)
    report = None
    if ds.ids("val"):  # the validation split, unaugmented, reports how well the probe detects
        xv, yv = draw_rows(runtime, ds, "val", args.val_windows, np.random.default_rng(args.seed + 1), 0.0, 0.0)
        report = detection_report(probe.predict(xv).reshape(-1), yv.reshape(-1))
    info = {"data": args.data, "data_mix": args.data_mix, "windows": args.windows, "context": args.context,
            "hidden": args.hidden, "train_rows": int(y.size),
            "train_sealed_rows": int(y.sum()), "train_log_loss": train_loss, "silence_pad": args.silence_pad,
            "augment": args.augment, "seed": args.seed, "val": report, "seconds": round(time.time() - t0, 1)}
    print("validation rows:", json.dumps(report, indent=1) if report else f"none ({args.data} has no val split)")

    def change(tmp: Path) -> dict:
        export_probe_graph(probe, runtime.contract.horizon, tmp / f"{GRAPH}.onnx")
        write_pose(tmp / POSE_FILE, sealed_lips_pose(load_template(src / runtime.manifest["template"]["file"])))
        credit_corpora(tmp, f"{GRAPH}.onnx (the closure probe) was fitted on", args.data, args.data_mix)
        m = at_current_schema(runtime.manifest, runtime.contract)
        m["graphs"][GRAPH] = closure_graph_spec(m["graphs"]["audio_encoder"]["outputs"][0], runtime.contract.horizon)
        m["closure"] = {**manifest_block(r, runtime.contract.vertex_count, PROBE_METHOD), "probe": info}
        return m

    rewrite_model_folder(src, out, change, args.threads)
    print(f"wrote {out} (closure guidance from {r.lo:g} to {r.hi:g})")
    return 0
