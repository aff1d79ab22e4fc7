"""`facepolicy realvoice --corpus`: the continuous-speech check (continuous.py) from the command
line, its per-language table with issue 13's bars marked, and its JSON."""
from __future__ import annotations

from .conditions import RealVoiceError
from .continuous import BARS, DEFAULT_MIN_SECONDS, DEFAULT_PER_LANGUAGE, continuous_check, meets

LABELS = {"model": "model", "heuristic": "loudness → jawOpen", "static": "static template", "reference": "rule reference"}
WORD_CHECK_ONLY = ("words", "conditions", "limit", "figure")


def add_arguments(p) -> None:
    g = p.add_argument_group("continuous speech (with --corpus)")
    g.add_argument("--corpus", default=None, help="check held-out utterances of this corpus (e.g. data/corpus-real) "
                                                  "instead of the isolated English words")
    g.add_argument("--split", default="test", help="the corpus split to draw from (default test)")
    g.add_argument("--languages", default=None, help="comma-separated languages (default: every one the split holds)")
    g.add_argument("--per-language", type=int, default=DEFAULT_PER_LANGUAGE,
                   help=f"utterances drawn per language (seeded; default {DEFAULT_PER_LANGUAGE})")
    g.add_argument("--min-seconds", type=float, default=DEFAULT_MIN_SECONDS,
                   help=f"only utterances at least this long (default {DEFAULT_MIN_SECONDS:g})")
    g.add_argument("--synthetic", default=None,
                   help="also the same languages' test split of this synthetic corpus (e.g. data/corpus-default)")


def cell(r: dict, key: str, spec: str, unit: str = "", bars: bool = False) -> str:
    v = r.get(key)
    if v is None:
        return "—"
    mark = {True: " ✓", False: " ✗", None: ""}[meets(key, v)] if bars else ""
    return f"{format(v, spec)}{unit}{mark}"


def markdown(result: dict) -> str:
    lines = ["| language | method | utterances (s of speech) | p b m | closed: all / inside speech | false / 10 s "
             "| vowel gap (mm) / ratio | bilabial gap (mm) | gap r | rest p50 (mm) |", "|---" * 10 + "|"]
    rows = [(lang, d["results"], f"{len(d['ids'])} ({d['results']['model']['speech_s']:.0f})")
            for lang, d in result["languages"].items()]
    rows.append(("all", result["all"], f"{sum(len(d['ids']) for d in result['languages'].values())} "
                                       f"({result['all']['model']['speech_s']:.0f})"))
    for lang, res, size in rows:
        for m, r in res.items():
            b = m == "model"  # the bars are the model's to meet
            lines.append(f"| {lang} | {LABELS[m]} | {size} | {r['bilabials']} ({r['inside_bilabials']} inside) "
                         f"| {cell(r, 'caught_pct', '.0f', ' %', b)} / {cell(r, 'inside_caught_pct', '.0f', ' %', b)} "
                         f"| {cell(r, 'false_per_10s', '.2f', '', b)} "
                         f"| {cell(r, 'vowel_gap_mm', '.2f')} / {cell(r, 'vowel_ratio', '.0%', '', b)} "
                         f"| {cell(r, 'bilabial_gap_mm', '.2f')} | {cell(r, 'gap_r', '.2f')} "
                         f"| {cell(r, 'rest_offset_p50_mm', '.2f')} |")
    return "\n".join(lines)


def bars_line() -> str:
    names = {"caught_pct": "closed", "inside_caught_pct": "closed inside speech", "false_per_10s": "false closures / 10 s",
             "vowel_ratio": "vowel gap / reference's"}
    return "the model's bars (✓ met, ✗ not): " + ", ".join(f"{names[k]} {op} {v:g}" for k, op, v in BARS)


def run(args) -> int:
    from ..contract.manifest import ManifestError
    from ..datasets.base import DatasetError
    from ..files import write_json_atomic
    from ..model.checkpoint import CheckpointError
    from .sources import articulation_choice, closure_choice, open_policy_on_head

    given = [f"--{k}" for k in WORD_CHECK_ONLY if getattr(args, k, None) is not None]
    if given:
        raise SystemExit(f"realvoice: {', '.join(given)} belong to the word check; leave them out with --corpus")
    if args.per_language < 1:
        raise SystemExit(f"realvoice: --per-language {args.per_language}: draw at least one utterance per language")
    languages = [s.strip() for s in args.languages.split(",") if s.strip()] if args.languages else None
    common = dict(languages=languages, per_language=args.per_language, min_seconds=args.min_seconds, seed=args.seed,
                  ddim_steps=args.ddim_steps, initial_noise_scale=args.initial_noise_scale,
                  baselines=not args.no_baselines, progress=True)
    model = args.model or args.checkpoint
    try:
        runtime = open_policy_on_head(model, args.template, args.threads, closure_choice(args), articulation_choice(args))
        out = {"real": continuous_check(model, args.corpus, split=args.split, runtime=runtime, **common)}
        if args.synthetic:
            # The synthetic corpus need not hold every language checked: those it lacks are left out.
            out["synthetic"] = continuous_check(model, args.synthetic, split="test", runtime=runtime, exclude={},
                                                strict=False, **{**common, "languages": languages or list(out["real"]["languages"])})
    except (RealVoiceError, DatasetError, CheckpointError, ManifestError) as exc:
        raise SystemExit(f"realvoice: {exc}") from exc
    first = out["real"]
    print(f"\nK = {first['ddim_steps']}, seed {first['seed']}, utterances of at least {first['min_seconds']:g} s, "
          f"each followed by 3 s of silence; {bars_line()}")
    if first["excluded"]:
        print("left out: " + "; ".join(f"{k} ({v})" for k, v in first["excluded"].items()))
    for name, r in out.items():
        held = "; ".join(f"{lang}: {', '.join(d['speakers'])}" for lang, d in r["languages"].items())
        print(f"\n{r['corpus']}, {r['split']} split (speakers: {held})\n")
        print(markdown(r))
    if args.json:
        write_json_atomic(args.json, out)
    return 0

