"""`facepolicy closure-probe`: closure guidance (docs/model-contract.md 6a) for a model folder that
is already exported, with no checkpoint needed: a logistic probe on the model's own audio features
(its audio encoder graph, frozen) learns which horizon rows show sealed lips (/p b m/), and the
folder is written again with the probe as its closure graph, the sealed-lips pose, a schema-3
manifest and a golden run that includes the guidance. The model's three graphs are not changed.

A model exported from a checkpoint can use its own viseme head instead (`export
--closure-guidance`); the probe is for a model whose checkpoint is gone, or to compare the two."""
from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

from ..animation.visemes import VISEME_ID
from ..contract.closure import GRAPH, POSE_FILE, VISEME, ClosureRange, manifest_block, sealed_lips_pose, write_pose
from ..contract.windows import audio_window, first_horizon_frame

PROBE_METHOD = "logistic probe on the frozen audio features"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="exported model folder (its audio encoder graph gives the features)")
    p.add_argument("--data", required=True, help="corpus the probe learns from (its train split; val for the report)")
    p.add_argument("--data-mix", default=None, help="other corpora and their shares, e.g. data/corpus-real=0.3")
    p.add_argument("--out", required=True, help="model folder to write (the model with closure guidance)")
    p.add_argument("--closure-guidance", type=float, nargs=2, metavar=("FROM", "TO"), required=True,
                   help="guidance strength clamp((p - FROM) / (TO - FROM), 0, 1) written to the manifest")
    p.add_argument("--windows", type=int, default=4000, help="training windows drawn (each gives H labelled rows)")
    p.add_argument("--val-windows", type=int, default=800)
    p.add_argument("--silence-pad", type=float, default=0.5, help="share of draws padded with silence, as in training")
    p.add_argument("--augment", type=float, default=0.8, help="share of draws microphone-augmented, as in training")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)


def draw_rows(runtime, ds, split: str, n_windows: int, rng, silence_pad: float, augment: float,
              batch: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """(features (N*H, A), sealed (N*H,) 0/1) of `n_windows` policy-step windows drawn as training
    draws them; row h is labelled with the viseme of the frame its action produces (x^{n0+h+1})."""
    from .batches import SequencePool, augmented_loader

    c = runtime.contract
    ids = ds.ids(split)
    weights = ds.draw_weights(split) if hasattr(ds, "draw_weights") else None
    pool = SequencePool(augmented_loader(ds, silence_pad, augment), ids, 256, rng, weights)
    session = runtime.sessions["audio_encoder"]
    feats, labels = [], []
    for start in range(0, n_windows, batch):
        pool.refresh(4)
        windows, rows = [], []
        for _ in range(min(batch, n_windows - start)):
            seq = pool.items[int(rng.integers(len(pool.items)))]
            cf = int(rng.integers(0, max(len(seq.vertices) - 1, 1)))
            frames = first_horizon_frame(c, cf) + np.arange(c.horizon) + 1
            vis = seq.viseme_ids
            if vis is None:
                raise SystemExit(f"closure-probe: {seq.id} has no viseme labels; the probe needs a facepolicy corpus")
            inside = (frames >= 0) & (frames < len(vis))
            rows.append(np.where(inside, vis[np.clip(frames, 0, len(vis) - 1)], 0) == VISEME_ID[VISEME])
            windows.append(audio_window(c, seq.audio, cf))
        feats.append(session.run(None, {"audio": np.stack(windows).astype(np.float32)})[0].reshape(-1, session.get_outputs()[0].shape[-1]))
        labels.append(np.concatenate(rows))
    return np.concatenate(feats), np.concatenate(labels).astype(np.float32)


def fit_probe(x: np.ndarray, y: np.ndarray, seed: int, epochs: int = 400):
    """Logistic regression (weight decay 1e-4), full batch: a torch Linear(A, 1) and its loss."""
    import torch

    torch.manual_seed(seed)
    lin = torch.nn.Linear(x.shape[1], 1)
    xs, ys = torch.from_numpy(x), torch.from_numpy(y)
    opt = torch.optim.Adam(lin.parameters(), lr=1e-2, weight_decay=1e-4)
    for _ in range(epochs):
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(lin(xs)[:, 0], ys)
        loss.backward()
        opt.step()
    return lin, loss.item()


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


def export_probe_graph(lin, horizon: int, audio_dim: int, path: Path) -> None:
    """closure.onnx: audio_features (batch, H, A) -> closure (batch, H) = sigmoid(w . f + b)."""
    import torch

    from ..contract.graphs import OPSET

    class Probe(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.lin = lin

        def forward(self, audio_features):
            return torch.sigmoid(self.lin(audio_features)[..., 0])

    with torch.no_grad():
        torch.onnx.export(Probe().eval(), (torch.randn(2, horizon, audio_dim),), str(path), dynamo=False,
                          opset_version=OPSET, input_names=["audio_features"], output_names=["closure"],
                          dynamic_axes={"audio_features": {0: "batch"}, "closure": {0: "batch"}})


def upgrade_manifest(m: dict, contract, r: ClosureRange, probe_info: dict) -> dict:
    """The model's manifest at schema 3 with the closure graph and block (schema-1 fields renamed)."""
    m = json.loads(json.dumps(m))
    if m["schema_version"] == 1:
        m["scheduler"]["ddim_steps"] = m["scheduler"].pop("default_steps")
        m["windows"]["lookahead_samples"] = contract.lookahead_samples
    m["schema_version"] = 3
    audio = m["graphs"]["audio_encoder"]["outputs"][0]
    m["graphs"][GRAPH] = {"file": f"{GRAPH}.onnx", "inputs": [audio],
                          "outputs": [{"name": "closure", "shape": ["batch", contract.horizon], "dtype": "float32"}]}
    m["closure"] = {**manifest_block(r, contract.vertex_count), "probe": probe_info}
    m["closure"]["method"] = m["closure"]["method"].replace("softmax of the model's viseme head", PROBE_METHOD)
    return m


def run(args) -> int:
    from ..contract.golden import rerun_golden_stream
    from ..contract.manifest import read_manifest, sha256_file
    from ..contract.runtimes import OnnxRuntime
    from ..cores import passive_omp_wait
    from ..datasets import open_dataset
    from ..datasets.mixture import open_mixture
    from ..files import replace_folder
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
    if runtime.contract.closure is not None:
        raise SystemExit(f"closure-probe: {src} already has closure guidance")
    ds = open_mixture(args.data, args.data_mix) if args.data_mix else open_dataset(args.data)
    if ds.template.shape != runtime.template.shape or not np.allclose(ds.template, runtime.template, atol=1e-6):
        raise SystemExit(f"closure-probe: {args.data} animates another head than {src}'s template")
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    x, y = draw_rows(runtime, ds, "train", args.windows, rng, args.silence_pad, args.augment)
    if not y.any():
        raise SystemExit(f"closure-probe: no /p b m/ frame among the {len(y)} rows drawn from {args.data}; "
                         "draw more --windows, or use a corpus with bilabials")
    lin, train_loss = fit_probe(x, y, args.seed)
    report = None
    if ds.ids("val"):  # the validation split, unaugmented, reports how well the probe detects
        xv, yv = draw_rows(runtime, ds, "val", args.val_windows, np.random.default_rng(args.seed + 1), 0.0, 0.0)
        with torch.no_grad():
            report = detection_report(torch.sigmoid(lin(torch.from_numpy(xv))[:, 0]).numpy(), yv)
    info = {"data": args.data, "data_mix": args.data_mix, "windows": args.windows, "train_rows": int(len(y)),
            "train_sealed_rows": int(y.sum()), "train_log_loss": train_loss, "silence_pad": args.silence_pad,
            "augment": args.augment, "seed": args.seed, "val": report, "seconds": round(time.time() - t0, 1)}
    print("validation rows:", json.dumps(report, indent=1) if report else f"none ({args.data} has no val split)")

    tmp = out.with_name(out.name + ".tmp-probe")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        shutil.copytree(src, tmp)
        export_probe_graph(lin, runtime.contract.horizon, x.shape[1], tmp / f"{GRAPH}.onnx")
        write_pose(tmp / POSE_FILE, sealed_lips_pose(load_template(src / runtime.manifest["template"]["file"])))
        notices = [Path(part) / "NOTICE" for part in [args.data] + [s.rpartition("=")[0] for s in (args.data_mix or "").split(",") if s]]
        with open(tmp / "NOTICE", "a") as f:  # the probe learned from these corpora: their credits travel with it
            for notice in notices:
                if notice.is_file() and notice.read_text().strip() not in (tmp / "NOTICE").read_text():
                    f.write(f"\n{GRAPH}.onnx (the closure probe) was fitted on {notice.parent.name}:\n\n{notice.read_text()}")
        manifest = upgrade_manifest(runtime.manifest, runtime.contract, r, info)
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
        # The golden stream is run again with the guidance on (same audio, same noise).
        guided = OnnxRuntime(tmp, threads=args.threads, verify=False)
        rerun_golden_stream(tmp, guided)
        manifest["files"] = {str(p.relative_to(tmp)): sha256_file(p)
                             for p in sorted(tmp.rglob("*")) if p.is_file() and p.name != "manifest.json"}
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
        read_manifest(tmp)  # every hash and field as a reader checks them
        replace_folder(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    print(f"wrote {out} (closure guidance from {r.lo:g} to {r.hi:g})")
    return 0
