"""The rows of the quality report: the paper's comparisons (Table I) and ablations (Table III),
each as model-config overrides of the full model. Every trained variant gets the same data, the
same optimiser steps and the same batch size (whole-sequence diffusion excepted, see below)."""
from __future__ import annotations

from dataclasses import dataclass, field

# A Λ = exp(-β r²) that equals 1 in float32 for any displacement the data reaches (r < 10 m):
# "without adaptive scaling" is then a = ε·D exactly, through the same code path.
NO_SCALING_BETA = 1e-12


@dataclass(frozen=True)
class Variant:
    slug: str  # run folder name under runs/report/
    label: str  # the table row
    group: str  # which comparison it belongs to
    kind: str = "trained"  # "trained", or a baseline without training: "static", "jaw"
    overrides: dict = field(default_factory=dict)  # ModelConfig fields
    seeds: int = 1
    paper: str = ""  # what the paper claims for it
    # A whole-sequence example is ~16 policy windows long: a quarter of the batch keeps its memory
    # and step time near the others' (same steps; each step still sees more frames).
    batch_divisor: int = 1

    def run_names(self) -> list[str]:
        if self.kind != "trained":
            return [self.slug]
        return [f"{self.slug}-s{s}" for s in range(self.seeds)]


def whole_sequence_overrides(frames: int, multiple: int = 16) -> dict:
    """One policy step covers x^1 .. x^{frames-1}: the horizon rounded up to `multiple` frames."""
    horizon = max(multiple, -(-(frames - 1) // multiple) * multiple)
    return {"whole_sequence": True, "horizon": horizon, "n_obs": 1, "n_act": horizon}


def all_variants(longest_clip_frames: int, seeds: int = 3) -> list[Variant]:
    """Seeded (`seeds` training runs each): the full model, the regression baseline and "w/o action";
    the others get one run and their spread from a bootstrap over test sequences."""
    return [
        Variant("full", "3DFacePolicy (full; H, N_obs, N_act = 16, 8, 8)", "method", seeds=seeds,
                paper="best on every metric"),
        Variant("regression", "deterministic regression, same encoders (FaceFormer-like)", "method", seeds=seeds,
                overrides={"decoder": "regression"},
                paper="FaceFormer/CodeTalker: worse MVE, FDD, UFVE than the full model (Table I); less smooth (Fig. 4)"),
        Variant("jaw", "loudness → jawOpen heuristic", "method", kind="jaw"),
        Variant("static", "static template", "method", kind="static"),
        Variant("no-action", "w/o action (diffusion in vertex space)", "action definition", seeds=seeds,
                overrides={"representation": "vertex"}, paper="much worse on every metric"),
        Variant("no-scaling", "w/o adaptive scaling (Λ = 1)", "action definition",
                overrides={"beta": NO_SCALING_BETA}, paper="worse"),
        Variant("no-policy", "w/o policy loop (plain diffusion over the whole sequence)", "diffusion policy",
                overrides=whole_sequence_overrides(longest_clip_frames), batch_divisor=4, paper="worse"),
        Variant("h8", "H, N_obs, N_act = 8, 4, 4", "horizon", overrides={"horizon": 8, "n_obs": 4, "n_act": 4},
                paper="worse (too little context)"),
        Variant("h24", "H, N_obs, N_act = 24, 12, 12", "horizon", overrides={"horizon": 24, "n_obs": 12, "n_act": 12},
                paper="worse"),
        Variant("no-rec", "w/o L_rec", "loss", overrides={"loss_rec": 0.0}, paper="worse, MVE and UFVE most"),
        Variant("no-vel", "w/o L_vel", "loss", overrides={"loss_vel": 0.0}, paper="worse, FDD most"),
        Variant("no-diff", "w/o L_diff", "loss", overrides={"loss_diff": 0.0}, paper="worse, FDD most"),
    ]


def select(variants: list[Variant], names: str | None) -> list[Variant]:
    """A comma-separated subset by slug ("full,regression"); None = all."""
    if not names:
        return variants
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    known = {v.slug: v for v in variants}
    unknown = [n for n in wanted if n not in known]
    if unknown:
        raise ValueError(f"unknown variant(s) {', '.join(unknown)}; the variants are {', '.join(known)}")
    return [known[n] for n in wanted]
