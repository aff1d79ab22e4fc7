"""The report's pictures: lip-vertex trajectories against the ground truth (the paper's Fig. 4),
mouth opening per viseme class, and a contact sheet of mouths at a few phonemes beside the
ground truth (Fig. 3). Faces are drawn with corpus.figures' flat-shaded renderer."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..animation.visemes import VISEME_CLASSES

# Which variants the figures show (all of them would be unreadable), and how.
SHOWN = [("full", "3DFacePolicy", "tab:blue", "-"), ("regression", "regression", "tab:orange", "-"),
         ("no-action", "w/o action", "tab:green", "-"), ("no-policy", "w/o policy loop", "tab:red", "-"),
         ("jaw", "loudness → jawOpen", "0.45", "--"), ("shipped", "shipped default model", "tab:purple", "-")]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path, dpi: int = 110) -> None:
    tmp = path.with_name(path.stem + f".tmp{os.getpid()}.png")
    fig.savefig(tmp, dpi=dpi)
    _plt().close(fig)
    os.replace(tmp, path)


def _shown(results):
    return [(slug, label, colour, style) for slug, label, colour, style in SHOWN
            if slug in results and results[slug].ok and results[slug].figures]


def trajectories(path: Path, ds, protocol: dict, results: dict) -> None:
    plt = _plt()
    seq = ds[protocol["figure_id"]]
    verts = protocol["trajectory_vertices"]
    tmpl = np.asarray(ds.template)
    t = np.arange(len(seq.vertices)) / ds.fps
    fig, axes = plt.subplots(len(verts), 1, figsize=(11, 2.3 * len(verts) + 0.6), sharex=True, squeeze=False)
    for row, pick in enumerate(verts):
        v, axis = pick["vertex"], pick["axis"]
        ax = axes[row, 0]
        for s, e, ph in seq.phones or []:
            if ph[:1] in ("p", "b", "m"):
                ax.axvspan(s, e, color="tab:red", alpha=0.12, lw=0)
        ax.plot(t, (seq.vertices[:, v, axis] - tmpl[v, axis]) * 1e3, color="k", lw=2.2, label="ground truth")
        for slug, label, colour, style in _shown(results):
            traj = results[slug].figures[0]["trajectory"]
            ax.plot(t, (traj[:, row, axis] - tmpl[v, axis]) * 1e3, color=colour, ls=style, lw=1.3, label=label)
        ax.set_ylabel(f"{pick['name']} (v{v})\n{'xyz'[axis]} offset (mm)", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=7, loc="lower left", bbox_to_anchor=(0, 1.0), frameon=False)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"Lip-vertex trajectories, {protocol['figure_id']} (red: /p b m/); seed-0 run of each model",
                 fontsize=9)
    fig.tight_layout()
    _save(fig, path)


def mouth_opening(path: Path, gt_by_class: dict[str, float], results: dict) -> None:
    plt = _plt()
    classes = [c for c in VISEME_CLASSES if c in gt_by_class]
    rows = [("ground truth", gt_by_class, "k")]
    rows += [(label, results[slug].opening_by_class, colour) for slug, label, colour, _ in _shown(results)]
    if "static" in results and results["static"].ok:
        rows.append(("static template", results["static"].opening_by_class, "0.8"))
    fig, ax = plt.subplots(figsize=(12, 3.8))
    width = 0.8 / len(rows)
    x = np.arange(len(classes))
    for k, (label, by_class, colour) in enumerate(rows):
        ax.bar(x + (k - (len(rows) - 1) / 2) * width, [by_class.get(c, np.nan) * 1e3 for c in classes], width,
               color=colour, label=label)
    ax.set_xticks(x, [f"{c}\n{VISEME_HINT.get(c, '')}" for c in classes], fontsize=8)
    ax.set_ylabel("mean inner-lip gap (mm)")
    ax.set_title("Mouth opening per viseme class (all evaluated frames; every run of each model pooled)", fontsize=9)
    ax.legend(fontsize=7, ncol=4)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    _save(fig, path)


VISEME_HINT = {"sil": "rest", "PP": "p b m", "FF": "f v", "TH": "θ ð", "DD": "t d", "kk": "k g", "CH": "tʃ ʃ",
               "SS": "s z", "nn": "n l", "RR": "r", "aa": "a ɑ", "E": "e ə", "I": "i ɪ", "O": "o ɔ", "U": "u w"}


def contact_sheet(path: Path, ds, protocol: dict, results: dict) -> None:
    from ..corpus.figures import _parts, draw_face

    plt = _plt()
    asset = ds.template_asset
    parts = _parts(ds.root / ds.manifest["template"]["dir"])
    extra = [(parts[n][0], parts[n][1], (0.95, 0.95, 0.95) if n == "teeth" else (0.25, 0.2, 0.18))
             for n in ("eyeLeft", "eyeRight", "teeth") if n in parts]
    picks = protocol["contact"]
    shown = [(s, label) for s, label, _, _ in _shown(results)]
    rows = [(None, "ground truth")] + shown
    lip = np.asarray(ds.template)[ds.lip]
    cx, cy = float(lip[:, 0].mean()), float(lip[:, 1].mean())
    fig, axes = plt.subplots(len(rows), len(picks), figsize=(2.3 * len(picks), 1.25 * len(rows) + 0.6), squeeze=False)
    for col, pick in enumerate(picks):
        seq = ds[pick["id"]]
        time = (pick["frame"] + 0.5) / ds.fps
        phone = next((p for s, e, p in seq.phones or [] if s <= time < e), "")
        for row, (slug, label) in enumerate(rows):
            frame = seq.vertices[pick["frame"]] if slug is None else results[slug].figures[0][f"contact_{col}"]
            ax = axes[row, col]
            draw_face(ax, frame, asset.faces, extra, xlim=(cx - 0.035, cx + 0.035), ylim=(cy - 0.02, cy + 0.016))
            if row == 0:
                ax.set_title(f"{pick['class']} /{phone}/\n{pick['id']} f{pick['frame']}", fontsize=7)
            if col == 0:
                ax.text(-0.05, 0.5, label, transform=ax.transAxes, ha="right", va="center", fontsize=8)
    fig.suptitle("Mouths at a few phonemes (middle frame of the longest segment of each class); seed-0 runs",
                 fontsize=9)
    fig.tight_layout(rect=(0.08, 0, 1, 1))
    _save(fig, path, dpi=90)  # flat-shaded polygons compress badly; this keeps the file near 0.5 MB


def gt_opening_by_class(ds, protocol: dict) -> dict[str, float]:
    from ..evaluate.metrics import mouth_opening as opening
    from .measures import opening_by_class, pool_by_class

    pair = tuple(protocol["mouth_pair"])
    per = []
    for sid in protocol["ids"]:
        seq = ds[sid]
        per.append({"opening_by_class": opening_by_class(opening(seq.vertices, pair), seq.viseme_ids)})
    return pool_by_class(per)

