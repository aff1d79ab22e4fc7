"""reports/quality.md: the tables, the verdicts on the paper's claims, and the figures."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .stats import LEVEL
from .variants import OURS, Variant

# (metric, header, factor from SI units); lower is better except mouth r.
COLUMNS = [("mve", "MVE (mm)", 1e3), ("lve", "LVE (mm²)", 1e6), ("fdd", "FDD (mm²)", 1e6),
           ("ufve", "UFVE (mm)", 1e3), ("lip_jerk", "lip jerk (m/s³)", 1.0), ("mouth_r", "mouth r ↑", 1.0)]
# Claims are tested on the paper's own metrics (Table III reports MVE, FDD, UFVE).
PAPER_METRICS = ("mve", "fdd", "ufve")
NAMES = {"mve": "MVE", "lve": "LVE", "fdd": "FDD", "ufve": "UFVE", "lip_jerk": "lip jerk", "mouth_r": "mouth r"}


@dataclass
class Context:
    mode: str
    command: str
    data: str
    split_sizes: dict[str, int]
    evaluated: int
    evaluated_seconds: float
    steps: int
    batch_size: int
    seeds: int
    seed: int
    model_sizes: dict
    ddim: str
    scaling: dict  # Λ statistics at the default β
    figures: dict[str, str] = field(default_factory=dict)  # name -> file, or a note why not drawn
    estimate: str = ""
    compute_s: float = 0.0  # training loops and evaluation of every run in the report
    fps: float = 30.0


def _num(x: float) -> str:
    if x == 0 or not np.isfinite(x):
        return f"{x:g}"
    return f"{x:.3g}" if abs(x) >= 1e-3 else f"{x:.2e}"


def _cell(r, metric: str, scale: float) -> str:
    s = r.summary.get(metric)
    if s is None:
        return "—"
    text = f"{_num(s.mean * scale)} [{_num(s.lo * scale)}, {_num(s.hi * scale)}]"
    if s.seed_sd is not None:
        text += f" sd {_num(s.seed_sd * scale)}"
    return text


def _diff_cell(r, metric: str, scale: float) -> str:
    d = r.versus_full.get(metric)
    if d is None:
        return "—"
    text = f"{d.delta * scale:+.3g} [{d.lo * scale:+.3g}, {d.hi * scale:+.3g}]"
    return f"**{text}**" if d.real else text


def _row_label(r) -> str:
    v: Variant = r.variant
    seeds = f" ({len(r.runs)} seeds)" if v.seeds > 1 and r.ok else ""
    return f"{v.label}{seeds}"


def values_table(results: dict, slugs: list[str]) -> list[str]:
    head = "| variant | " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [head, "|---" * (len(COLUMNS) + 1) + "|"]
    for slug in slugs:
        r = results.get(slug)
        if r is None:
            continue
        if not r.ok:
            lines.append(f"| {r.variant.label} | " + " | ".join([f"*{r.status}*"] + ["—"] * (len(COLUMNS) - 1)) + " |")
            continue
        lines.append(f"| {_row_label(r)} | " + " | ".join(_cell(r, m, s) for m, _, s in COLUMNS) + " |")
    return lines


def difference_table(results: dict, slugs: list[str]) -> list[str]:
    lines = ["| variant − full model | " + " | ".join(c[1] for c in COLUMNS) + " |", "|---" * (len(COLUMNS) + 1) + "|"]
    for slug in slugs:
        r = results.get(slug)
        if r is None or slug == "full" or not r.ok or not r.versus_full:
            continue
        lines.append(f"| {r.variant.label} | " + " | ".join(_diff_cell(r, m, s) for m, _, s in COLUMNS) + " |")
    return lines


def verdict(r, metric: str, higher_is_worse: bool = True) -> str:
    """How the variant (not the full model) fares on `metric`: "worse", "better" or not resolved."""
    d = r.versus_full.get(metric)
    if d is None:
        return "not measured"
    if not d.real:
        return "no real difference"
    worse = d.delta > 0 if higher_is_worse else d.delta < 0
    return "worse" if worse else "better"


def claims(results: dict) -> tuple[list[str], list[str], list[str]]:
    """Table rows, and the lists of claims that hold / do not hold on our data."""
    rows = ["| paper's claim | our data: how the variant fares against the full model | holds? |", "|---|---|---|"]
    hold, fail = [], []
    full = results.get("full")
    if full is None or not full.ok:
        return rows + ["| — | the full model has not been evaluated yet | — |"], hold, fail

    def add(claim: str, r, metrics, expect: str, who: str, higher_is_worse=True):
        if r is None or not r.ok:
            rows.append(f"| {claim} | *{r.status if r else 'not run'}* | — |")
            return
        found = {m: verdict(r, m, higher_is_worse) for m in metrics}
        # Name the variant in every verdict: "MVE: better" alone reads as if the full model were.
        text = ", ".join(f"{NAMES[m]}: " + (f"{who} {v}" if v in ("worse", "better") else v) for m, v in found.items())
        good = [m for m, v in found.items() if v == expect]
        opposite = [m for m, v in found.items() if v not in (expect, "no real difference", "not measured")]
        if len(good) == len(metrics):
            mark = "yes"
        elif good and opposite:
            mark = f"mixed (as claimed: {', '.join(NAMES[m] for m in good)}; the opposite: " \
                   f"{', '.join(NAMES[m] for m in opposite)})"
        elif good:
            mark = f"partly ({', '.join(NAMES[m] for m in good)})"
        elif opposite:
            mark = "no: the opposite"
        else:
            mark = "no: not resolved"
        rows.append(f"| {claim} | {text} | {mark} |")
        (hold if mark == "yes" or mark.startswith("partly") else fail).append(f"{claim}: {mark}; {text}")

    reg = results.get("regression")
    add("the full model beats a deterministic regression (Table I)", reg, PAPER_METRICS, "worse", "regression")
    if reg is not None and reg.ok and "lip_jerk" in reg.versus_full:
        d = reg.versus_full["lip_jerk"]
        v = "no real difference" if not d.real else ("regression rougher" if d.delta > 0 else "regression smoother")
        mark = "yes" if v == "regression rougher" else ("no: the opposite" if d.real else "no: not resolved")
        gt = float(reg.values["gt_lip_jerk"].mean())
        v += f" (lower jerk = smoother; ground truth {_num(gt)} m/s³; a face that moves less is smoother too)"
        rows.append(f"| its trajectories are smoother than regression's (Fig. 4) | lip jerk: {v} | {mark} |")
        (hold if mark == "yes" else fail).append(f"smoother than regression (Fig. 4): {mark}; lip jerk: {v}")
    for slug, claim, who in (("no-action", "w/o action is worse (Table III)", "w/o action"),
                             ("no-scaling", "w/o adaptive scaling is worse (Table III)", "w/o scaling"),
                             ("no-policy", "w/o the policy loop is worse (Table III)", "w/o policy loop"),
                             ("h8", "horizon 8/4/4 is worse than 16/8/8 (Table III)", "8/4/4"),
                             ("h24", "horizon 24/12/12 is worse than 16/8/8 (Table III)", "24/12/12"),
                             ("no-rec", "w/o L_rec is worse (Table III)", "w/o L_rec"),
                             ("no-vel", "w/o L_vel is worse (Table III)", "w/o L_vel"),
                             ("no-diff", "w/o L_diff is worse (Table III)", "w/o L_diff")):
        add(claim, results.get(slug), PAPER_METRICS, "worse", who)
    return rows, hold, fail


def speed_table(results: dict, slugs: list[str], fps: float) -> list[str]:
    lines = ["| variant | parameters | train steps | train s/step | eval ms/policy step | real-time factor | "
             "stream = offline (max |Δ|, m) |", "|---|---|---|---|---|---|---|"]
    for slug in slugs:
        r = results.get(slug)
        if r is None or not r.ok:
            continue
        runs = r.runs
        audio_s = sum(s["frames"] for e in runs for s in e["per_sequence"]) / fps
        infer = sum(e["inference_s"] for e in runs)
        rtf = f"{audio_s / infer:.1f}×" if infer > 0 else "—"
        if r.variant.kind not in ("trained", "checkpoint"):
            lines.append(f"| {r.variant.label} | — | — | — | — | {rtf} | — |")
            continue
        params = runs[0].get("parameters", 0) / 1e6
        steps = int(np.mean([e["train_steps"] for e in runs]))
        sps = np.mean([e["trained_s"] / max(e["train_steps"], 1) for e in runs])
        ms = 1e3 * infer / max(sum(e["policy_steps"] for e in runs), 1)
        diff = max(e.get("stream_vs_offline_max_abs_m", float("nan")) for e in runs)
        lines.append(f"| {r.variant.label} | {params:.2f} M | {steps} | {sps:.2f} | {ms:.1f} | {rtf} | {diff:g} |")
    return lines


METHOD_ROWS = ["full", "regression", "jaw", "static", "shipped"]
ABLATION_ROWS = ["no-action", "no-scaling", "no-policy", "h8", "full", "h24", "no-rec", "no-vel", "no-diff"]
OUR_ROWS = ["full", *OURS]  # beyond the paper: the lip-region loss, class-balanced visemes


def _budget_caveat(ctx: Context, results: dict) -> list[str]:
    """How short the variants' training is next to the shipped model's, which changes what the verdicts mean."""
    shipped = results.get("shipped")
    if shipped is None or not shipped.ok:
        return []
    steps = int(np.mean([e["train_steps"] for e in shipped.runs]))
    scale = shipped.runs[0].get("initial_noise_scale")
    sampled = f"; it is sampled as shipped, starting noise × {scale:g}, the variants at × 1" if scale not in (None, 1.0) else ""
    return [f"- **Budget**: {ctx.steps} steps is {ctx.steps / steps:.0%} of the shipped model's {steps}, "
            "which is what fits every variant and seed into the report's 2.5-hour "
            "budget. The verdicts are about models trained this briefly; the shipped row shows what the full "
            f"model reaches with the longer budget{sampled}."]


def write(ctx: Context, results: dict, protocol: dict) -> str:
    quick = ctx.mode == "quick"
    out = ["# Quality report: 3DFacePolicy on the corpus's speaker-disjoint test split", ""]
    if quick:
        out += [f"> **Quick mode — a smoke test, not a result.** Every model trained for only {ctx.steps} optimiser "
                f"steps (batch {ctx.batch_size}) and {ctx.evaluated} test sequences were evaluated. The numbers show "
                "that every variant trains, runs and is measured; they say nothing about how the methods compare. "
                "The full report is `facepolicy report` (see *Reproduce*).", ""]
    out += [f"Generated by `{ctx.command}` ({ctx.mode} mode, seed {ctx.seed}; its runs took {ctx.compute_s / 60:.0f} min "
            "of training and evaluation, summed over runs, on this machine while other work shared it; what it "
            "costs on free cores is under *Speed and streaming*).", "",
            "## Setup", "",
            f"- **Data**: `{ctx.data}`; splits by voice (train {ctx.split_sizes['train']}, val {ctx.split_sizes['val']}, "
            f"test {ctx.split_sizes['test']} sequences). Evaluated: {ctx.evaluated} test sequences "
            f"({ctx.evaluated_seconds / 60:.1f} min of speech), evenly spread over the test voices.",
            f"- **Training**: every trained variant gets the same data, {ctx.steps} AdamW steps of batch {ctx.batch_size} "
            "(the whole-sequence variant: the same frames per step, i.e. batch × 16 / horizon whole clips), the same augmentation, "
            f"EMA weights evaluated. Seeded variants: {ctx.seeds} training seeds each. Model sizes: "
            f"{ctx.model_sizes or 'the defaults of model/config.py'}.",
            *_budget_caveat(ctx, results),
            f"- **Inference**: the reference streaming loop (closed loop on the model's own states, exactly the "
            f"browser's algorithm), DDIM {ctx.ddim}, the same noise for every variant on a given sequence and seed.",
            "- **Spread**: each cell is the mean over sequences (and seeds) with its "
            f"{LEVEL:.0%} bootstrap interval over test sequences; `sd` is the standard deviation over training seeds. "
            "A difference to the full model is **bold** when it is real: its paired bootstrap interval excludes 0 "
            "*and* it exceeds what training-seed noise alone gives (2 × the full model's seed sd × √(1/S₁ + 1/S₂)).",
            ""]
    out += ["## Comparison with baselines (the paper's Table I)", ""] + values_table(results, METHOD_ROWS) + [""]
    out += ["## Ablations (the paper's Table III)", ""] + values_table(results, ABLATION_ROWS) + [""]
    if any(results.get(s) is not None and results[s].ok for s in OUR_ROWS if s != "full"):
        out += ["## Beyond the paper: losses aimed at the lips", "",
                "Two changes tried for lip sync, each alone on the full model: L_lip, the mean squared error of the "
                "225 lip vertices reconstructed from the predicted clean actions (mm², as L_rec but over the lips "
                "only; L_rec averages over the whole head, where the lips are 8 % of the vertices), added with the "
                "weight given; and the auxiliary viseme loss with each class weighted by its batch frequency to the "
                "power −½, so that the few, short closure frames (PP) count.", ""]
        out += values_table(results, OUR_ROWS) + [""]
    out += ["## Differences to the full model", ""] + difference_table(
        results, METHOD_ROWS + ABLATION_ROWS + [s for s in OUR_ROWS if s != "full"]) + [""]
    rows, hold, fail = claims(results)
    out += ["## The paper's claims on our data", ""]
    if quick:
        out += ["*(Quick mode: with this little training the verdicts below are not evidence either way.)*", ""]
    out += rows + [""]
    out += ["Where the claims hold on our data (fully, or on some metrics with no real difference on the rest):", ""]
    out += ([f"- {h}" for h in hold] or ["- none"]) + [""]
    out += ["Where they do not (no real difference, the opposite, or mixed):", ""]
    out += ([f"- {f}" for f in fail] or ["- none"]) + [""]
    sc = ctx.scaling
    if sc:
        out += [f"Adaptive scaling, measured on the evaluated clips: with the paper's β = {sc['beta']:g} and "
                f"displacements in metres, Λ = exp(−β‖D‖²) lies in [{sc['min']:.4f}, 1] (median {sc['median']:.5f}), "
                "so a = ε·Λ·D differs from ε·D by at most "
                f"{(1 - sc['min']) * 100:.2g} %: the ablation can only differ by training noise in these units "
                "(VOCASET, also in metres, is in the same position).", ""]
    out += ["## Figures", ""]
    for name, title in (("trajectories", "Lip-vertex trajectories against the ground truth (as the paper's Fig. 4)"),
                        ("mouth-opening", "Mouth opening per viseme class"),
                        ("contact-sheet", "Mouths at a few phonemes beside the ground truth (as Fig. 3)")):
        f = ctx.figures.get(name, "not drawn")
        out += [f"### {title}", "", f"![{title}]({f})" if f.endswith(".png") else f"*{f}*", ""]
    out += ["## Speed and streaming", "",
            "Training seconds per step and evaluation time were measured on this machine while the report ran "
            "(2 CPU cores, shared). *stream = offline*: the largest vertex difference between feeding one clip's "
            "audio in 128-sample blocks, stepping as soon as a window is complete (as the browser does), and "
            "inference over the whole clip at once, on the same noise.", ""]
    out += speed_table(results, METHOD_ROWS + [s for s in ABLATION_ROWS + OUR_ROWS if s != "full"], ctx.fps) + [""]
    if ctx.estimate:
        out += [ctx.estimate, ""]
    out += ["## Notes", "",
            "- MVE: mean vertex L2 error; LVE: per frame the largest squared L2 error over the 225 lip vertices, "
            "averaged; UFVE: mean L2 error over the upper face; FDD: |Δ| of the upper-face dynamics (std over time of "
            "each vertex's squared displacement from the template, averaged; CodeTalker's definition); lip jerk: mean "
            "norm of the third time derivative of the lip vertices (the ground truth's is given below; "
            "closer to it is better, not lower); mouth r: correlation of the predicted inner-lip gap with the ground truth's over "
            "each sequence (ours; 0 for a face that does not move).",
            "- The paper's units are VOCASET metres scaled (×10⁻³ mm etc.); ours are plain mm. Absolute values "
            "are not comparable across datasets: the corpus's faces are rule-animated from phone timings "
            "(docs/data.md), not captured.",
            "- *w/o policy loop*: one diffusion sample covers the whole clip (horizon ≥ the longest test clip), "
            "conditioned on its audio only; training windows start at the first frame.",
            "- *Regression*: the same encoders and the same denoiser network called once on a zero input, trained "
            "on the clean target with the same losses; it runs in the same closed loop, so like FaceFormer it is "
            "autoregressive on its own past frames.",
            "- *w/o adaptive scaling*: β = 10⁻¹², where Λ is within 10⁻¹⁰ of 1 for any displacement: a = ε·D to "
            "float32 precision.",
            ]
    gt = results.get("static")
    if gt is not None and gt.ok and "gt_lip_jerk" in gt.values:
        out += [f"- Ground-truth lip jerk on the evaluated sequences: {_num(float(gt.values['gt_lip_jerk'].mean()))} m/s³."]
    if protocol.get("mouth_note"):
        out += [f"- Mouth opening not measured: {protocol['mouth_note']}."]
    out += ["", "## Reproduce", "", "```sh", "facepolicy report            # full mode: resumable, runs/report/<variant>/",
            "facepolicy report --quick    # the smoke test (minutes)",
            "# on two cores, two processes share the rows; the last one to finish writes the whole report",
            "# (CHECKPOINT: the shipped model's training checkpoint, evaluated beside the variants):",
            "facepolicy report --variants full,regression,no-action,no-scaling,no-policy --shipped CHECKPOINT &",
            "facepolicy report --variants h8,h24,no-rec,no-vel,no-diff,lip0.25,lip1,viseme-balanced --shipped CHECKPOINT",
            "```", ""]
    return "\n".join(out)
