"""Gather the finished runs of every variant into arrays the tables and figures read."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .measures import METRICS, pool_by_class
from .stats import Difference, Summary, compare, summarize
from .variants import Variant


@dataclass
class VariantResult:
    variant: Variant
    status: str  # "ok", "not run", "failed: ...", "unavailable: ..."
    runs: list[dict] = field(default_factory=list)  # eval.json of each finished run
    figures: list[dict] = field(default_factory=list)  # eval.npz of each finished run
    values: dict[str, np.ndarray] = field(default_factory=dict)  # metric -> (runs, sequences)
    summary: dict[str, Summary] = field(default_factory=dict)
    versus_full: dict[str, Difference] = field(default_factory=dict)
    opening_by_class: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def load_variant(runs: Path, variant: Variant, protocol_id: str) -> VariantResult:
    evals, figs, problems = [], [], []
    for name in variant.run_names():
        d = runs / name
        if (d / "failed.json").is_file():
            problems.append(f"failed: {json.loads((d / 'failed.json').read_text())['reason']}")
            continue
        if (d / "unavailable.json").is_file():
            problems.append(f"unavailable: {json.loads((d / 'unavailable.json').read_text())['reason']}")
            continue
        f = d / "eval.json"
        if not f.is_file():
            continue
        e = json.loads(f.read_text())
        if e.get("protocol") != protocol_id:
            continue  # evaluated under another protocol: stale, not mixed in
        evals.append(e)
        with np.load(d / "eval.npz") as z:
            figs.append({k: z[k] for k in z.files})
    if problems:
        return VariantResult(variant, problems[0], evals, figs)
    if len(evals) < len(variant.run_names()):
        done = f" ({len(evals)} of {len(variant.run_names())} runs done)" if evals else ""
        return VariantResult(variant, "not run" + done, evals, figs)
    r = VariantResult(variant, "ok", evals, figs)
    metrics = [m for m in METRICS if all(m in s for e in evals for s in e["per_sequence"])]
    r.values = {m: np.array([[s[m] for s in e["per_sequence"]] for e in evals], np.float64) for m in metrics}
    r.values["gt_lip_jerk"] = np.array([[s["gt_lip_jerk"] for s in e["per_sequence"]] for e in evals], np.float64)
    r.opening_by_class = pool_by_class([s for e in evals for s in e["per_sequence"]])
    return r


def collect(runs: Path, variants: list[Variant], protocol_id: str, seed: int) -> dict[str, VariantResult]:
    """All variants' results with summaries and paired differences to the full model (same
    bootstrap seed every time, so the report is reproducible)."""
    results = {v.slug: load_variant(runs, v, protocol_id) for v in variants}
    for r in results.values():
        if r.ok:
            for m, v in r.values.items():
                if not np.all(np.isfinite(v)):
                    raise ValueError(f"{runs}: variant {r.variant.slug} has non-finite {m} values")
                r.summary[m] = summarize(v, np.random.default_rng([seed, 1, hash_name(r.variant.slug, m)]))
    full = results.get("full")
    if full is not None and full.ok:
        for r in results.values():
            if r.ok and r.variant.slug != "full":
                for m in r.values:
                    if m in full.values and m != "gt_lip_jerk":
                        r.versus_full[m] = compare(r.values[m], full.values[m],
                                                   np.random.default_rng([seed, 2, hash_name(r.variant.slug, m)]))
    return results


def hash_name(*parts: str) -> int:
    """A stable small integer per name (Python's hash() changes between processes)."""
    import zlib

    return zlib.crc32("/".join(parts).encode())
