"""The aligner: the IPA -> phone-class map covers every engine's phones and falls back sensibly;
Viterbi recovers known boundaries from hand-made scores, keeps minimum durations and the phone
order, and skips optional pauses; a tiny model trains on a tiny generated corpus and aligns;
a missing checkpoint says how to make one."""
from __future__ import annotations

import json

import numpy as np
import pytest

from facepolicy.aligner.classes import CLASS_ID, N_CLASSES, SILENCE_ID, WILDCARD, base_letters, known, phone_states
from facepolicy.aligner.viterbi import align_scores, normalise_phones
from facepolicy.speech import phones as tables

C = CLASS_ID


def all_table_phones() -> set[str]:
    out = set(tables.ARPABET_TO_IPA.values()) | set(tables.MRPA_EXTRA.values()) | set(tables.SAMPA_TO_IPA.values())
    for db in tables.MBROLA_DATABASES.values():
        out |= set(db.values())
    return out


def test_every_engine_phone_maps_to_known_classes():
    phones = all_table_phones()
    assert len(phones) > 100
    unknown = sorted(p for p in phones if p and not known(p))
    assert unknown == []
    assert all(phone_states(p) == () for p in phones if p == "")
    assert all(1 <= len(phone_states(p)) <= 3 for p in phones if p)


def test_classes_follow_articulation_and_marks_are_dropped():
    assert phone_states("p") == (C["stop_lab_vl"],) and phone_states("m") == (C["nasal_lab"],)
    assert phone_states("ˈaː") == phone_states("a") == phone_states("ä") == (C["v_open_front"],)
    assert phone_states("tʲ") == phone_states("tʰ") == phone_states("t̪") == (C["stop_cor_vl"],)
    assert phone_states("aɪ") == (C["v_open_front"], C["v_close_front"])  # diphthong: two targets
    assert phone_states("tʃ") == phone_states("ʧ") == (C["stop_cor_vl"], C["sib_post_vl"])  # affricate
    assert phone_states("ç") == (C["fric_dor_vl"],)  # a letter of its own, not c + cedilla
    assert phone_states("ɚ") == (C["v_mid_central"], C["rhotic"])
    assert phone_states("ɛ̃") == (C["v_mid_front"],) and phone_states("l̩") == (C["lateral"],)
    assert phone_states("ʔ") == (SILENCE_ID,)
    assert base_letters("ˈɔːɹ") == "ɔɹ"


def test_unseen_letters_fall_back_to_any_speech_sound():
    assert phone_states("ǂ") == (WILDCARD,)  # a click: no class, but still a sound to align
    assert phone_states("ː") == (WILDCARD,)  # only marks
    assert phone_states("ʲ") == (C["glide_pal"],)  # a lone palatalisation is a glide
    assert len(phone_states("aɪəʊ")) == 3  # capped: first, middle, last
    assert not known("ǂ") and known("ʃ")


def scores_for(segments: list[tuple[int, int]], n: int, strength: float = 4.0) -> np.ndarray:
    """(T, C) log scores: class c is likely on frames [a, b) of each (c, frames) run."""
    s = np.full((n, N_CLASSES), -strength)
    t = 0
    for c, frames in segments:
        s[t:t + frames, c] = 0.0
        t += frames
    return s


def test_viterbi_recovers_known_boundaries_exactly():
    runs = [(SILENCE_ID, 5), (C["stop_lab_vl"], 4), (C["v_open_front"], 10), (C["nasal_cor"], 6), (SILENCE_ID, 3),
            (C["sib_alv_vl"], 7), (C["v_close_front"], 9), (SILENCE_ID, 6)]
    T = sum(n for _, n in runs)
    phones = normalise_phones(["p", "a", "n", "", "s", "i"])
    segs = align_scores(scores_for(runs, T), phones, 0.01, T * 0.01, min_frames=2)
    got = [(round(s, 4), round(e, 4), phones[k]) for s, e, k in segs]
    want, t = [], 0
    for (c, n), p in zip(runs, ["", "p", "a", "n", "", "s", "i", ""]):
        want.append((round(t * 0.01, 4), round((t + n) * 0.01, 4), p))
        t += n
    assert got == want


def test_viterbi_keeps_minimum_duration_and_order():
    # /b/ has evidence on one frame only; with min_frames=3 it must still get three frames.
    runs = [(C["v_open_front"], 10), (C["stop_lab_vd"], 1), (C["v_mid_back"], 10)]
    phones = normalise_phones(["a", "b", "o"])
    segs = align_scores(scores_for(runs, 21), phones, 0.01, 0.21, min_frames=3)
    spoken = [(s, e, phones[k]) for s, e, k in segs if phones[k]]
    assert [p for *_, p in spoken] == ["a", "b", "o"]
    assert all(round((e - s) / 0.01) >= 3 for s, e, _ in spoken)
    # Order is kept even when the evidence runs backwards: the path cannot revisit a phone.
    back = [(C["v_mid_back"], 10), (C["v_open_front"], 10)]
    segs = align_scores(scores_for(back, 20), normalise_phones(["a", "o"]), 0.01, 0.2, min_frames=2)
    names = [normalise_phones(["a", "o"])[k] for *_, k in segs]
    assert names.index("a") < names.index("o")
    assert all(e >= s for s, e, _ in segs) and all(a[1] == b[0] for a, b in zip(segs, segs[1:]))


def test_optional_pauses_are_skipped_without_silence_and_short_audio_still_aligns():
    runs = [(C["v_open_front"], 8), (C["nasal_lab"], 6), (C["v_open_front"], 8)]
    phones = normalise_phones(["a", "", "m", "a"])
    segs = align_scores(scores_for(runs, 22), phones, 0.01, 0.22, min_frames=2)
    assert [phones[k] for *_, k in segs] == ["a", "m", "a"]  # no pause in the audio: none in the output
    # Fewer frames than phones need: the minimum duration gives way, then an even split.
    segs = align_scores(np.zeros((3, N_CLASSES)), normalise_phones(["a", "b", "c", "d"]), 0.01, 0.03, min_frames=3)
    assert len(segs) >= 3 and segs[-1][1] == pytest.approx(0.03)


def test_missing_checkpoint_tells_how_to_train(tmp_path, monkeypatch):
    from facepolicy.aligner import AlignerError, align, load_aligner

    monkeypatch.setattr(align, "DEFAULT_CHECKPOINT", tmp_path / "aligner.pt")
    monkeypatch.setattr(align, "REFINED_CHECKPOINT", tmp_path / "refined.pt")
    with pytest.raises(AlignerError, match=r"aligner\.pt; train one with `facepolicy aligner train`"):
        load_aligner()

    with pytest.raises(AlignerError, match="facepolicy aligner train"):
        load_aligner(tmp_path / "none.pt")
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(AlignerError, match="facepolicy aligner train"):
        load_aligner(tmp_path / "bad.pt")


@pytest.fixture(scope="module")
def tiny_corpus(tmp_path_factory):
    from facepolicy.corpus.generate import generate

    root = tmp_path_factory.mktemp("aligner") / "corpus"
    generate(root, "tiny", seed=0, workers=1, engines={"espeak"}, progress=False)
    return root


def test_tiny_model_trains_and_aligns(tiny_corpus, tmp_path):
    torch = pytest.importorskip("torch")
    from facepolicy.aligner import load_aligner
    from facepolicy.aligner.check import boundary_errors
    from facepolicy.aligner.data import frame_labels, read_corpus
    from facepolicy.aligner.train import TrainConfig, train

    utts = read_corpus(tiny_corpus, "train")
    assert utts and all(u.audio.dtype == np.int16 for u in utts)
    labels = frame_labels(utts[0].phones, 100)
    assert labels.shape == (100,) and set(labels.tolist()) <= set(range(N_CLASSES))
    small = dict(n_mels=16, channels=16, hidden=16, kernel=3)
    out = tmp_path / "a.pt"
    config = TrainConfig(data=str(tiny_corpus), out=str(out), minutes=10, batch_size=2, max_s=2.0, log_every=2,
                         ckpt_every=3, val_utterances=2, model=small, max_steps=6)
    summary = train(config, log=lambda *a: None)
    assert summary["step"] == 6 and out.is_file()
    ck = torch.load(out, weights_only=True)
    assert ck["step"] == 6 and len(ck["log_prior"]) == N_CLASSES and ck["history"]
    aligner = load_aligner(out)
    u = read_corpus(tiny_corpus, "test")[0]
    phones = [p for _, _, p in u.phones]
    audio = u.samples()
    result = aligner.align(audio, 16000, [p for p in phones if p])
    assert result[0][0] == 0.0 and result[-1][1] == pytest.approx(len(audio) / 16000)
    assert all(type(s) is float and type(e) is float and isinstance(p, str) for s, e, p in result)
    assert all(e > s for s, e, _ in result) and all(a[1] == pytest.approx(b[0]) for a, b in zip(result, result[1:]))
    assert [p for *_, p in result if p] == [p for p in phones if p]
    spans = aligner.align_indexed(audio, 16000, phones)
    assert len(spans) == len(phones) and boundary_errors(u.phones, spans).shape == (len(phones) - 1,)
    # Resampled input works too (8 kHz in, same phones out).
    from scipy.signal import resample_poly

    assert [p for *_, p in aligner.align(resample_poly(audio, 1, 2), 8000, phones) if p] == [p for p in phones if p]
    assert json.loads(json.dumps(result))  # plain floats and strings
    # One pass of Viterbi training's first half: aligned utterances become training examples.
    from facepolicy.aligner.refine import align_all

    kept, stats = align_all(aligner, [(u.id, audio, phones)], keep=1.0)
    assert stats["kept"] == 1 and [p for *_, p in kept[0].phones if p] == [p for p in phones if p]
