"""Figures for docs/data.md, drawn from a generated corpus: a few frames of one utterance and
its jawOpen / mouthClose tracks against its phones.

    python -m facepolicy.corpus.figures --corpus data/corpus-default --out docs/images
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..datasets import open_dataset
from ..template.arkit import ARKIT_INDEX
from ..template.gltf import GltfReader


def _parts(template_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    reader = GltfReader(template_dir / "template.glb")
    out = {}
    for mesh in reader.gltf.meshes:
        prim = mesh.primitives[0]
        out[mesh.name] = (reader.accessor(prim.attributes.POSITION).astype(np.float32),
                          reader.accessor(prim.indices, dequantize=False).astype(np.int64).reshape(-1, 3))
    return out


def draw_face(ax, head: np.ndarray, faces: np.ndarray, extra: list[tuple[np.ndarray, np.ndarray, tuple]],
              xlim=(-0.104, 0.104), ylim=(-0.13, 0.078)):
    """Flat-shaded front view (painter's algorithm), light from the upper front."""
    from matplotlib.collections import PolyCollection

    light = np.array([0.3, 0.4, 1.0]) / np.linalg.norm([0.3, 0.4, 1.0])
    polys, colours, depth = [], [], []
    for verts, tris, base in [(head, faces, (0.93, 0.78, 0.68))] + extra:
        tri = verts[tris]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        facing = n[:, 2] > 0
        shade = 0.35 + 0.65 * np.clip(n @ light, 0, 1)
        polys.append(tri[facing][:, :, :2])
        colours.append(np.clip(np.array(base)[None] * shade[facing, None], 0, 1))
        depth.append(tri[facing][:, :, 2].mean(1))
    polys, colours, depth = np.concatenate(polys), np.concatenate(colours), np.concatenate(depth)
    order = np.argsort(depth)
    ax.add_collection(PolyCollection(polys[order], facecolors=colours[order], edgecolors="none"))
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.axis("off")


def pick_utterance(ds, split: str = "train") -> str:
    """A short utterance with bilabials and open vowels, from a non-espeak engine if possible."""
    best, best_score = None, -1.0
    for sid in ds.ids(split):
        meta = ds.manifest["sequences"][sid]
        if not 2.0 < meta["seconds"] < 3.6:
            continue
        text = meta["text"].lower()
        score = sum(text.count(c) for c in "pbm") + (5 if not sid.startswith("espeak") else 0)
        if score > best_score:
            best, best_score = sid, score
    return best or ds.ids(split)[0]


def main(argv: list[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corpus", default="data/corpus-default")
    p.add_argument("--out", default="docs/images")
    p.add_argument("--id", default=None, help="sequence id (default: a short utterance with /p b m/)")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ds = open_dataset(args.corpus)
    sid = args.id or pick_utterance(ds)
    seq = ds[sid]
    weights, _ = ds.weights(sid)
    meta = ds.manifest["sequences"][sid]
    fps = ds.fps
    t = (np.arange(len(weights)) + 0.5) / fps

    # Tracks against phones.
    fig, ax = plt.subplots(figsize=(11, 3.6))
    ax.plot(t, weights[:, ARKIT_INDEX["jawOpen"]], label="jawOpen", lw=2)
    ax.plot(t, weights[:, ARKIT_INDEX["mouthClose"]], label="mouthClose", lw=2)
    ax.plot(t, weights[:, ARKIT_INDEX["mouthPucker"]], label="mouthPucker", lw=1.2, alpha=0.8)
    ax.plot(t, weights[:, ARKIT_INDEX["mouthFunnel"]], label="mouthFunnel", lw=1.2, alpha=0.8)
    shown = [ARKIT_INDEX[k] for k in ("jawOpen", "mouthClose", "mouthPucker", "mouthFunnel")]
    top = float(weights[:, shown].max()) * 1.4 + 0.02
    for s, e, ph in seq.phones:
        bil = ph[:1] in ("p", "b", "m")
        if bil:
            ax.axvspan(s, e, color="tab:red", alpha=0.15, lw=0)
        ax.axvline(s, color="0.8", lw=0.5)
        if ph:
            ax.text(0.5 * (s + e), top * 0.97, ph, ha="center", va="top", fontsize=8, color="tab:red" if bil else "0.3")
    ax.set_ylim(0, top)
    ax.set_xlim(0, t[-1] + 0.5 / fps)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("ARKit weight")
    ax.set_title(f"{sid}: \u201c{meta['text']}\u201d (red: /p b m/, lips sealed)", fontsize=9)
    ax.legend(loc="upper right", bbox_to_anchor=(1.0, 0.86), fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "corpus-tracks.png", dpi=110)
    plt.close(fig)

    # A few frames: the most open vowel, a bilabial, the most rounded frame, rest.
    jaw, close, pucker = (weights[:, ARKIT_INDEX[k]] for k in ("jawOpen", "mouthClose", "mouthPucker"))
    picks = {"rest (first frame)": 0, "most open": int(np.argmax(jaw - close)),
             "bilabial closure": int(np.argmax(np.where(close > 0.03, close, -1))), "most rounded": int(np.argmax(pucker))}
    parts = _parts(ds.root / ds.manifest["template"]["dir"])
    extra = [(parts[n][0], parts[n][1], (0.95, 0.95, 0.95) if n == "teeth" else (0.25, 0.2, 0.18))
             for n in ("eyeLeft", "eyeRight", "teeth") if n in parts]
    fig, axes = plt.subplots(2, len(picks), figsize=(3 * len(picks), 5.6), gridspec_kw={"height_ratios": [3, 1.6]})
    lip = seq.vertices[0][ds.lip]
    cx, cy = float(lip[:, 0].mean()), float(lip[:, 1].mean())
    for k, (label, f) in enumerate(picks.items()):
        draw_face(axes[0, k], seq.vertices[f], ds.template_asset.faces, extra)
        draw_face(axes[1, k], seq.vertices[f], ds.template_asset.faces, extra,  # the mouth, closer
                  xlim=(cx - 0.04, cx + 0.04), ylim=(cy - 0.022, cy + 0.018))
        phone = next((p for s, e, p in seq.phones if s <= t[f] < e), "")
        axes[0, k].set_title(f"{label}\nframe {f}, /{phone}/", fontsize=9)
    fig.suptitle(f"{sid}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "corpus-frames.png", dpi=110)
    plt.close(fig)
    print(f"wrote {out / 'corpus-tracks.png'} and {out / 'corpus-frames.png'} from {sid}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
