"""`facepolicy realspeech [fetch|convert|align|build|all]`: the corpus of real recorded speech.

  fetch    apt-get download the sources' pinned packages into the cache, unpack them (dpkg-deb -x)
  convert  every utterance -> 16 kHz mono float WAV, trimmed and levelled, with its record
  align    phone timings: pocketsphinx for English, the project's any-language aligner for the rest
  build    face targets by the corpus's rules -> a facepolicy-corpus folder (default data/corpus-real)
  all      the four in order (the default)

Every step is cached and resumable: what is done is skipped, and nothing half-written is left
behind (temporary names, renamed when complete)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

STEPS = ("fetch", "convert", "align", "build", "all")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = __doc__
    parser.add_argument("step", nargs="?", choices=STEPS, default="all", help="which step (default all)")
    parser.add_argument("--sources", default=None,
                        help="comma-separated sources (default: every default source: tuxpaint, fillets, "
                             "asterisk-{en,es,fr,it,ru}, festvox-ru)")
    parser.add_argument("--allow-licence", action="store_true",
                        help="include sources whose licence is not GPL / CC-BY / CC-BY-SA / BSD-like (never for models/default)")
    parser.add_argument("--cache", default="data/cache/realspeech", help="download/unpack/convert/align cache")
    parser.add_argument("--out", default="data/corpus-real", help="corpus folder the build step writes")
    parser.add_argument("--aligner", choices=["auto", "pocketsphinx", "project"], default="auto",
                        help="auto: pocketsphinx for English, the project's aligner (facepolicy.aligner) for other "
                             "languages where it exists; pocketsphinx: English only; project: every language")
    parser.add_argument("--retry-failed", action="store_true", help="align again the utterances whose alignment failed before")
    parser.add_argument("--languages", default=None, help="align/build only these languages (espeak-ng codes, comma-separated)")
    parser.add_argument("--hold-out-languages", default=None,
                        help="languages kept out of training entirely (default: it,bg)")
    parser.add_argument("--template", default=None, help="template folder (default: the shipped head)")
    parser.add_argument("--seed", type=int, default=0, help="seed for speaker styles, levels and splits (default 0)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes for conversion (default 1)")
    parser.add_argument("--force", action="store_true", help="replace an existing corpus folder (swapped in when complete)")


def run(args: argparse.Namespace) -> int:
    from .fetch import ToolMissing, fetch
    from .sources import select_sources

    cache = Path(args.cache)
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    try:
        sources = select_sources(args.sources.split(",") if args.sources else None, args.allow_licence)
    except (ValueError, PermissionError) as exc:
        log(f"facepolicy realspeech: {exc}")
        return 2
    languages = set(args.languages.split(",")) if args.languages else None
    step = args.step
    try:
        roots = {}
        if step in ("fetch", "convert", "all"):
            for s in sources:
                roots[s.name] = fetch(s, cache, log)
        if step in ("convert", "all"):
            from .convert import convert_source

            for s in sources:
                convert_source(s, roots[s.name], cache, workers=args.workers, log=log)
        if step in ("align", "all"):
            from .align import align_sources

            align_sources(sources, cache, args.aligner, languages, log=log, retry_failed=args.retry_failed)
        if step in ("build", "all"):
            from .build import build

            hold = args.hold_out_languages.split(",") if args.hold_out_languages else None
            m = build(Path(args.out), sources, cache, aligner=args.aligner, languages=languages, held_out_languages=hold,
                      seed=args.seed, template_dir=args.template, replace=args.force, log=log)
            d = m["durations"]
            print(f"wrote {args.out}: {m['counts']['sequences']} sequences, {d['total_hours']:.2f} h "
                  f"(train {d['by_split_hours']['train']:.2f} / val {d['by_split_hours']['val']:.2f} / "
                  f"test {d['by_split_hours']['test']:.2f}), {m['counts']['voices']} speakers, "
                  f"{len(m['languages'])} languages; held out: {', '.join(m['held_out_languages'])}")
    except (ToolMissing, FileExistsError, FileNotFoundError) as exc:
        log(f"facepolicy realspeech: {exc}")
        return 2
    return 0


if __name__ == "__main__":  # python -m facepolicy.realspeech.cli: the same as `facepolicy realspeech`
    _parser = argparse.ArgumentParser(prog="facepolicy realspeech")
    add_arguments(_parser)
    sys.exit(run(_parser.parse_args()))
