"""`facepolicy corpus`: generate the synthetic talking-face corpus."""
from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default=None, help="output folder (default: data/corpus-<size>)")
    parser.add_argument("--size", choices=["tiny", "default"], default="default",
                        help="tiny: seconds, for tests; default: the training corpus (about 3 h of speech, 51 voices)")
    parser.add_argument("--seed", type=int, default=0, help="seed for texts, styles, splits (default 0)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--template", default=None,
                        help="template folder from `facepolicy template` (default: the shipped head, models/default)")
    parser.add_argument("--engines", default=None, help="comma-separated subset of espeak,mbrola,flite,festival")
    parser.add_argument("--force", action="store_true", help="replace an existing corpus folder (swapped in when the new one is complete)")


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from .generate import generate

    out = Path(args.out or f"data/corpus-{args.size}")
    engines = set(args.engines.split(",")) if args.engines else None
    try:
        m = generate(out, args.size, seed=args.seed, workers=args.workers, template_dir=args.template, engines=engines,
                     replace=args.force)
    except (FileExistsError, FileNotFoundError) as exc:
        print(f"facepolicy corpus: {exc}", file=sys.stderr)
        return 2
    d = m["durations"]
    print(f"wrote {out}: {m['counts']['sequences']} sequences, {d['total_hours']:.2f} h "
          f"(train {d['by_split_hours']['train']:.2f} / val {d['by_split_hours']['val']:.2f} / test {d['by_split_hours']['test']:.2f}), "
          f"{m['counts']['voices']} voices, {len(m['languages'])} languages, held-out engine {m['held_out_engine']}, "
          f"{m['generation']['seconds']:.0f} s")
    return 0
