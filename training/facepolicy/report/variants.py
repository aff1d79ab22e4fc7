"""The rows of the quality report: the paper's comparisons (Table I) and ablations (Table III),
each as model-config overrides of the full model. Every trained variant gets the same data, the
same optimiser steps and the same batch size (whole-sequence diffusion excepted, see below)."""
from __future__ import annotations

from dataclasses import dataclass, field

# A Λ = exp(-β r²) within 1e-10 of 1 for any displacement the data reaches (r < 10 m):
# "without adaptive scaling" is then a = ε·D to float32 precision, through the same code path.
NO_SCALING_BETA = 1e-12
LIP_LOSS_WEIGHTS = (0.25, 1.0)
# Our additions beyond the paper's comparisons (their own section of the report).
OURS = [*(f"lip{w:g}" for w in LIP_LOSS_WEIGHTS), "viseme-balanced"]


@dataclass(frozen=True)
class Variant:
    slug: str  # run folder name under runs/report/
    label: str  # the table row
    group: str  # which comparison it belongs to
    kind: str = "trained"  # "trained"; "checkpoint" (evaluate an existing one); baselines "static", "jaw"
    overrides: dict = field(default_factory=dict)  # ModelConfig fields
    seeds: int = 1
    paper: str = ""  # what the paper claims for it
    # Every variant sees the same frames per step: a whole-sequence example is horizon/16 policy
    # windows long, so its batch is that much smaller (32 windows of 16 frames = 2 clips of 256).
    batch_divisor: int = 1
    checkpoint: str = ""  # kind "checkpoint": the training checkpoint evaluated
    initial_noise_scale: float | None = None  # DDIM's starting-noise scale; None = the model config's
    ddim_steps: int | None = None  # DDIM steps; None = the model config's (the report's --ddim-steps wins)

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
                overrides=(whole := whole_sequence_overrides(longest_clip_frames)),
                batch_divisor=max(1, whole["horizon"] // 16), paper="worse"),
        Variant("h8", "H, N_obs, N_act = 8, 4, 4", "horizon", overrides={"horizon": 8, "n_obs": 4, "n_act": 4},
                paper="worse (too little context)"),
        Variant("h24", "H, N_obs, N_act = 24, 12, 12", "horizon", overrides={"horizon": 24, "n_obs": 12, "n_act": 12},
                paper="worse"),
        Variant("no-rec", "w/o L_rec", "loss", overrides={"loss_rec": 0.0}, paper="worse, MVE and UFVE most"),
        Variant("no-vel", "w/o L_vel", "loss", overrides={"loss_vel": 0.0}, paper="worse, FDD most"),
        Variant("no-diff", "w/o L_diff", "loss", overrides={"loss_diff": 0.0}, paper="worse, FDD most"),
        # Ours, not the paper's: the lip region's reconstruction weighted up (ModelConfig.loss_lip).
        *[Variant(f"lip{w:g}", f"+ lip-region loss (L_lip × {w:g}; ours)", "loss", overrides={"loss_lip": w})
          for w in LIP_LOSS_WEIGHTS],
        Variant("viseme-balanced", "class-balanced viseme loss (inverse √frequency; ours)", "loss",
                overrides={"viseme_balance": 0.5}),
    ]


def shipped_variant(checkpoint: str, initial_noise_scale: float | None = None, ddim_steps: int | None = None) -> Variant:
    """An existing checkpoint (the shipped default model) evaluated under the same protocol, sampled
    as the shipped manifest samples it (its scheduler's step count and starting-noise scale, both
    set at export, not in the checkpoint)."""
    sampled = ", ".join(([f"K = {ddim_steps}"] if ddim_steps is not None else []) +
                        ([f"s = {initial_noise_scale:g}"] if initial_noise_scale is not None else []))
    return Variant("shipped", f"shipped default model (`{checkpoint}`, its own training budget"
                   f"{', sampled at ' + sampled if sampled else ''})", "method",
                   kind="checkpoint", checkpoint=checkpoint, initial_noise_scale=initial_noise_scale,
                   ddim_steps=ddim_steps)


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
