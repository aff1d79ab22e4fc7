"""Convert a source's recordings to the corpus's audio: 16 kHz mono float WAV, decoded with ffmpeg
(G.722 with `-f g722`), the silence at both ends trimmed to a margin (never inside the speech),
speech level brought to the synthetic corpus's -24 dBFS RMS (± 3 dB, drawn per utterance).

`convert_source` writes `converted/<source>.partial/<key>.wav` (each file written to a temporary
name and renamed), then `records.json`, and renames the folder to `converted/<source>` when every
utterance is done. A finished source is skipped; an interrupted one resumes from its complete wavs."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import asdict
from fractions import Fraction
from pathlib import Path

import numpy as np
import soundfile as sf
from scipy.signal import resample_poly

from ..corpus.generate import SAMPLE_RATE, stable_int, to_speech_level
from .fetch import require_tool
from .sources import Item, Source, source_items

FRAME_S = 0.02
MARGIN_S = 0.25  # silence kept before the first and after the last speech frame
SILENCE_DB = 40.0  # frames this far below the loud level (95th percentile of frame RMS) are silence
MIN_SPEECH_S = 0.3


class ConversionError(RuntimeError):
    pass


def decode(path: str | Path, decoder: str = "", sample_rate: int = SAMPLE_RATE) -> np.ndarray:
    """Any audio file -> float32 mono at `sample_rate`. Ogg Vorbis and WAV are read in-process
    (libsndfile, resampled with a polyphase filter: a fourteenth of an ffmpeg process's cost);
    everything else, and `decoder` formats (e.g. 'g722' for headerless G.722), through ffmpeg."""
    if not decoder:
        try:
            audio, sr = sf.read(str(path), dtype="float32", always_2d=True)
        except (RuntimeError, sf.LibsndfileError):
            audio = None
        if audio is not None and len(audio):
            audio = audio.mean(axis=1)
            if sr != sample_rate:
                r = Fraction(sample_rate, sr)
                audio = resample_poly(audio.astype(np.float64), r.numerator, r.denominator).astype(np.float32)
            if not np.all(np.isfinite(audio)):
                raise ConversionError(f"{path}: non-finite samples")
            return audio
    return decode_ffmpeg(path, decoder, sample_rate)


def decode_ffmpeg(path: str | Path, decoder: str = "", sample_rate: int = SAMPLE_RATE) -> np.ndarray:
    ffmpeg = require_tool("ffmpeg")
    args = [ffmpeg, "-nostdin", "-v", "error"] + (["-f", decoder] if decoder else []) + [
        "-i", str(path), "-ac", "1", "-ar", str(sample_rate), "-f", "f32le", "-"]
    res = subprocess.run(args, capture_output=True, timeout=120)
    if res.returncode != 0:
        raise ConversionError(f"ffmpeg could not decode {path}: {res.stderr.decode(errors='replace').strip()[-300:]}")
    audio = np.frombuffer(res.stdout, np.float32).copy()
    if not len(audio) or not np.all(np.isfinite(audio)):
        raise ConversionError(f"{path}: no audio, or non-finite samples")
    return audio


def frame_db(audio: np.ndarray, sample_rate: int, frame_s: float = FRAME_S) -> np.ndarray:
    n = max(1, int(frame_s * sample_rate))
    k = len(audio) // n
    if k == 0:
        return np.array([20 * np.log10(np.sqrt(np.mean(audio.astype(np.float64) ** 2)) + 1e-10)])
    frames = audio[:k * n].astype(np.float64).reshape(k, n)
    return 20 * np.log10(np.sqrt(np.mean(frames ** 2, axis=1)) + 1e-10)


def trim_silence(audio: np.ndarray, sample_rate: int, margin_s: float = MARGIN_S) -> tuple[np.ndarray, float, float]:
    """Cut silence before the first and after the last speech frame down to `margin_s` (long
    silences at the ends carry nothing, and the face there is at rest anyway); pauses inside the
    speech are kept. Returns (audio, seconds cut at the start, seconds cut at the end)."""
    db = frame_db(audio, sample_rate)
    loud = np.percentile(db, 95)
    speech = np.nonzero(db > max(loud - SILENCE_DB, -70.0))[0]
    if not len(speech):
        return audio, 0.0, 0.0
    n = int(FRAME_S * sample_rate)
    start = max(0, speech[0] * n - int(margin_s * sample_rate))
    end = min(len(audio), (speech[-1] + 1) * n + int(margin_s * sample_rate))
    return audio[start:end], start / sample_rate, (len(audio) - end) / sample_rate


def normalize_level(audio: np.ndarray, seed: int) -> np.ndarray:
    """Speech level as the synthetic corpus has it, drawn reproducibly from the utterance's seed."""
    return to_speech_level(audio, np.random.default_rng([seed, 3]))


def write_wav_atomic(path: Path, audio: np.ndarray, sample_rate: int = SAMPLE_RATE) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    sf.write(tmp, audio, sample_rate, subtype="FLOAT", format="WAV")
    os.replace(tmp, path)


def write_text_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def convert_item(item: Item, root: Path, out_dir: Path) -> dict:
    """Decode, trim and level one utterance into out_dir/<key>.wav; its record (without the source's
    licence, which `convert_source` adds)."""
    wav = out_dir / f"{item.key}.wav"
    rec = {"id": item.key, "source": item.source, "language": item.language, "speaker": item.speaker,
           "person": item.person, "text": item.text, "original": item.audio, **item.extra}
    if wav.is_file():  # done before an interruption: written atomically, so complete
        info = sf.info(wav)
        return {**rec, "seconds": round(info.frames / info.samplerate, 3), "samples": int(info.frames)}
    audio = decode(root / item.audio, item.decoder)
    original_s = len(audio) / SAMPLE_RATE
    cut_start = cut_end = 0.0
    if "lab" not in item.extra:  # reference phone labels are timed on the untrimmed recording
        audio, cut_start, cut_end = trim_silence(audio, SAMPLE_RATE)
    if len(audio) < MIN_SPEECH_S * SAMPLE_RATE:
        raise ConversionError(f"{item.audio}: {len(audio) / SAMPLE_RATE:.2f} s of audio after trimming; too short")
    audio = normalize_level(audio, stable_int(f"{item.source}/{item.key}"))
    write_wav_atomic(wav, audio)
    return {**rec, "seconds": round(len(audio) / SAMPLE_RATE, 3), "samples": int(len(audio)),
            "original_seconds": round(original_s, 3), "trimmed_start": round(float(cut_start), 3), "trimmed_end": round(float(cut_end), 3)}


def _convert_task(task):
    item, root, out_dir = task
    try:
        return convert_item(item, Path(root), Path(out_dir)), None
    except ConversionError as exc:
        return None, (item.key, str(exc))


def converted_dir(source: Source, cache: Path) -> Path:
    return cache / "converted" / source.name


def load_records(source: Source, cache: Path) -> list[dict] | None:
    """The converted records of a source, or None if it has not been converted completely."""
    path = converted_dir(source, cache) / "records.json"
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))["records"]


def require_records(source: Source, cache: Path) -> list[dict]:
    """The converted records, for the steps that come after conversion."""
    records = load_records(source, cache)
    if records is None:
        raise FileNotFoundError(f"source {source.name} is not converted yet; run `facepolicy realspeech convert`")
    return records


def convert_source(source: Source, root: Path, cache: Path, workers: int = 1, log=print) -> list[dict]:
    """Convert every utterance of `source` (unpacked at `root`). Skipped if done already."""
    done = load_records(source, cache)
    if done is not None:
        log(f"realspeech: {source.name}: converted already ({len(done)} utterances)")
        return done
    final = converted_dir(source, cache)
    tmp = final.with_name(final.name + ".partial")
    items = source_items(source.name, root)
    keys = [i.key for i in items]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})[:5]
        raise ConversionError(f"{source.name}: duplicate utterance keys {dup}")
    tmp.mkdir(parents=True, exist_ok=True)
    tasks = [(item, str(root), str(tmp)) for item in items]
    records, failed = [], {}
    if workers > 1:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(workers) as pool:
            results = list(pool.imap(_convert_task, tasks, chunksize=8))
    else:
        results = [_convert_task(t) for t in tasks]
    for rec, fail in results:
        if rec is not None:
            records.append({**rec, "licence": source.licence, "attribution": source.attribution})
        else:
            failed[fail[0]] = fail[1]
    for key, msg in sorted(failed.items()):
        print(f"realspeech: {source.name}/{key} left out: {msg}", file=sys.stderr)
    # Reference phone labels kept beside the audio (festvox-ru: for checking an aligner).
    for rec in records:
        if "lab" in rec:
            dst = tmp / "labels" / f"{rec['id']}.lab"
            dst.parent.mkdir(exist_ok=True)
            shutil.copyfile(root / rec["lab"], dst)
            rec["lab"] = f"labels/{rec['id']}.lab"
    keep = {f"{r['id']}.wav" for r in records}
    for stale in tmp.glob("*.wav"):  # left by an earlier run of an older item list
        if stale.name not in keep:
            stale.unlink()
    meta = {"source": asdict(source), "records": records, "failed": failed,
            "seconds": round(sum(r["seconds"] for r in records), 1)}
    write_text_atomic(tmp / "records.json", json.dumps(meta, ensure_ascii=False, indent=0))
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    log(f"realspeech: {source.name}: {len(records)} utterances, {meta['seconds'] / 60:.1f} min ({len(failed)} left out)")
    return records
