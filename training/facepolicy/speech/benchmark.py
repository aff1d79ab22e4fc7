"""Print how fast each engine speaks on this machine (real-time factor = audio seconds per
compute second), single process:  python -m facepolicy.speech.benchmark"""
from __future__ import annotations

import time

from .base import EngineUnavailable, Voice

TEXTS = ["Bob may pick a cup of tea before the big match.", "She measured the beige treasure with great pleasure.",
         "The hungry dog chewed a huge bone in the yard.", "Please put the paper back in the blue box."]
VOICES = [Voice("espeak", "en-US+m3", "en-us", "x"), Voice("mbrola", "us1", "en-us", "x"), Voice("flite", "slt", "en-us", "x"),
          Voice("festival", "kal_diphone", "en-us", "x"), Voice("festival", "cmu_us_slt_arctic_hts", "en-us", "x"),
          Voice("piper", "joe", "en-us", "x")]


def main() -> int:
    from ..corpus.generate import engine_for

    print(f"{'engine':10s} {'voice':24s} {'audio s':>8s} {'compute s':>10s} {'x real time':>12s}")
    for v in VOICES:
        try:
            engine = engine_for(v.engine)
        except EngineUnavailable as exc:
            print(f"{v.engine:10s} {v.name:24s} unavailable: {exc}")
            continue
        engine.synthesize(TEXTS[0], v)  # warm up
        t0 = time.perf_counter()
        audio = sum(len(s.audio) / s.sample_rate for s in (engine.synthesize(t, v) for t in TEXTS))
        dt = time.perf_counter() - t0
        print(f"{v.engine:10s} {v.name:24s} {audio:8.1f} {dt:10.2f} {audio / dt:12.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
