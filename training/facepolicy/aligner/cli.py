"""`facepolicy aligner train|check|refine`: train the aligner on the synthetic corpus, measure
its boundary error (festvox-ru's labels, pocketsphinx on English, the synthetic test split), and
refine it on real speech by Viterbi training."""
from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="aligner_command", required=True)
    t = sub.add_parser("train", help="train the frame classifier on a corpus (resumes an existing --out)")
    t.add_argument("--data", default="data/corpus-default", help="corpus folder (facepolicy corpus)")
    t.add_argument("--out", default=None, help="checkpoint (default data/aligner/aligner.pt)")
    t.add_argument("--minutes", type=float, default=18.0, help="training minutes in all, resumed runs included")
    t.add_argument("--batch-size", type=int, default=16)
    t.add_argument("--lr", type=float, default=2e-3)
    t.add_argument("--threads", type=int, default=1)
    t.add_argument("--seed", type=int, default=0)
    c = sub.add_parser("check", help="boundary error against festvox-ru's labels, pocketsphinx (English), the synthetic test split")
    c.add_argument("--checkpoint", default=None,
                   help="aligner checkpoint (default data/aligner/refined.pt if present, else data/aligner/aligner.pt)")
    c.add_argument("--data", default="data/corpus-default", help="corpus for the synthetic check")
    c.add_argument("--json", default="data/aligner/check.json")
    c.add_argument("--only", nargs="*", default=None, choices=["festvox-ru", "english", "synthetic"])
    c.add_argument("--limit", type=int, default=None, help="at most this many utterances per check")
    c.add_argument("--threads", type=int, default=1)
    c.add_argument("--no-tune", dest="tune", action="store_false",
                   help="keep the checkpoint's alignment settings instead of choosing them on festvox-ru's dev part")
    c.add_argument("--min-frames", type=int, default=None, help="override the minimum phone duration (frames of 10 ms)")
    c.add_argument("--prior-scale", type=float, default=None, help="override the prior scale")
    c.add_argument("--save-settings", action="store_true", help="store the chosen alignment settings in the checkpoint")
    r = sub.add_parser("refine", help="Viterbi training on real speech: align, fine-tune on the alignments, repeat")
    r.add_argument("--init", default=None, help="checkpoint to start from (default data/aligner/aligner.pt)")
    r.add_argument("--out", default="data/aligner/refined.pt")
    r.add_argument("--data", default="data/corpus-default", help="synthetic corpus mixed into each pass")
    r.add_argument("--passes", type=int, default=2)
    r.add_argument("--minutes", type=float, default=4.0, help="fine-tuning minutes per pass")
    r.add_argument("--real-fraction", type=float, default=0.5, help="share of each batch drawn from real speech")
    r.add_argument("--threads", type=int, default=1)


def run(args: argparse.Namespace) -> int:
    if args.aligner_command == "train":
        from .align import DEFAULT_CHECKPOINT
        from .train import TrainConfig, train

        config = TrainConfig(data=args.data, out=args.out or str(DEFAULT_CHECKPOINT), minutes=args.minutes,
                             batch_size=args.batch_size, lr=args.lr, threads=args.threads, seed=args.seed)
        summary = train(config)
        print(f"aligner: {summary['step']} steps, {summary['minutes']:.1f} min -> {summary['checkpoint']}")
        return 0
    if args.aligner_command == "check":
        from .check import run_check

        return run_check(args)
    if args.aligner_command == "refine":
        from .refine import run_refine

        return run_refine(args)
    raise SystemExit(f"unknown aligner command {args.aligner_command}")
