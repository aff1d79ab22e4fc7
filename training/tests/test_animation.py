"""Animation rules: phones -> visemes -> ARKit weights -> vertices on the real template."""
from __future__ import annotations

import numpy as np
import pytest
from facepolicy.animation import SpeakerStyle, UpperFaceModel, animate, viseme_segments
from facepolicy.animation.coarticulation import blend, frame_times, viseme_track
from facepolicy.animation.visemes import VISEME_CLASSES, VISEME_ID
from facepolicy.template.arkit import ARKIT_INDEX

SR, FPS = 16000, 30.0


@pytest.fixture(scope="module")
def upper(template):
    return UpperFaceModel.from_capture(template.capture_weights, template.capture_fps, FPS)


def lip_opening_mm(template, vertices):
    """Vertical gap between the inner edges of the upper and lower lip on the midline."""
    t = template
    mid = t.lip[np.abs(t.neutral[t.lip, 0]) < 0.003]
    jaw = np.linalg.norm(t.morph_deltas[ARKIT_INDEX["jawOpen"]][mid], axis=1)
    upper_lip, lower_lip = mid[jaw < 0.3 * jaw.max()], mid[jaw >= 0.3 * jaw.max()]
    u = upper_lip[np.argmin(t.neutral[upper_lip, 1])]
    lo = lower_lip[np.argmax(t.neutral[lower_lip, 1])]
    return (vertices[:, u, 1] - vertices[:, lo, 1]) * 1000


def speech_like(phones, loud=0.3, seed=0):
    """A voiced signal that is loud in phones and silent in pauses."""
    rng = np.random.default_rng(seed)
    n = int(phones[-1][1] * SR)
    t = np.arange(n) / SR
    env = np.zeros(n)
    for s, e, p in phones:
        if p:
            env[int(s * SR):int(e * SR)] = loud
    return (env * (np.sin(2 * np.pi * 140 * t) + 0.1 * rng.standard_normal(n))).astype(np.float32)


def run(template, upper, phones, style=SpeakerStyle(), audio=None, seed=0):
    audio = speech_like(phones) if audio is None else audio
    w, vis = animate(phones, audio, SR, FPS, style, upper, np.random.default_rng(seed))
    return w, vis, template.vertices(w)


def seq(*items, t0=0.3):
    """[(phone, duration)] -> phones with a leading and trailing pause."""
    out, t = [(0.0, t0, "")], t0
    for p, d in items:
        out.append((t, t + d, p))
        t += d
    out.append((t, t + 0.4, ""))
    return out


def frames_of(phones, k):
    s, e, _ = phones[k]
    times = frame_times(int(round(phones[-1][1] * FPS)), FPS)
    return np.flatnonzero((times >= s) & (times < e))


def test_viseme_rules():
    assert viseme_segments("b") == [(0.0, "PP")] and viseme_segments("m̩") == [(0.0, "PP")]
    assert viseme_segments("tʃ") == [(0.0, "CH")] and viseme_segments("t") == [(0.0, "DD")]
    assert viseme_segments("aɪ") == [(0.0, "aa"), (0.5, "I")]
    assert viseme_segments("ɑː") == [(0.0, "aa")] and viseme_segments("uː") == [(0.0, "U")]
    assert viseme_segments("") == [(0.0, "sil")]
    with pytest.raises(ValueError, match="no viseme rule"):
        viseme_segments("¤")


@pytest.mark.parametrize("bilabial", ["p", "b", "m"])
def test_lips_close_at_bilabials_between_open_vowels(template, upper, bilabial):
    phones = seq(("ɑ", 0.2), (bilabial, 0.07), ("ɑ", 0.2))
    for style in (SpeakerStyle(), SpeakerStyle(articulation=1.2, jaw=1.15, jaw_loudness=1.0, asymmetry=0.25)):
        w, vis, v = run(template, upper, phones, style)
        gap = lip_opening_mm(template, v)
        closed = frames_of(phones, 2)
        assert len(closed) >= 1
        assert gap[closed].max() < 0.5, f"lips open {gap[closed].max():.2f} mm at /{bilabial}/"
        assert gap[frames_of(phones, 1)].max() > 6.0 and gap[frames_of(phones, 3)].max() > 6.0
        assert (vis[closed] == VISEME_ID["PP"]).all()


def test_very_short_bilabial_still_closes_one_frame(template, upper):
    phones = seq(("ɑ", 0.2), ("b", 0.02), ("ɑ", 0.2))
    gap = lip_opening_mm(template, run(template, upper, phones)[2])
    assert gap.min() < 0.5
    s, e, _ = phones[2]
    assert abs(np.argmin(gap[5:-5]) + 5 - 0.5 * (s + e) * FPS) <= 1.5


def test_open_vowels_open_wider_than_close_vowels(template, upper):
    phones = seq(("ɑ", 0.25), ("t", 0.06), ("i", 0.25), ("t", 0.06), ("u", 0.25))
    w, _, v = run(template, upper, phones)
    gap = lip_opening_mm(template, v)
    a, i, u = (gap[frames_of(phones, k)].max() for k in (1, 3, 5))
    assert a > 8.0 and a > i + 2.0 and a > u + 2.0
    # /u/ is rounded, /i/ spread.
    fu, fi = frames_of(phones, 5), frames_of(phones, 3)
    assert w[fu, ARKIT_INDEX["mouthPucker"]].mean() > 0.4 > w[fi, ARKIT_INDEX["mouthPucker"]].mean()
    assert w[fi, ARKIT_INDEX["mouthStretch_L"]].mean() > w[fu, ARKIT_INDEX["mouthStretch_L"]].mean()


def test_coarticulation_anticipates_rounding_and_is_not_a_step(template, upper):
    phones = seq(("s", 0.15), ("t", 0.08), ("u", 0.3))  # "stoo": lips round during /s t/
    w, _, _ = run(template, upper, phones)
    pucker = w[:, ARKIT_INDEX["mouthPucker"]]
    before = frames_of(phones, 2)  # the /t/ before /u/
    assert pucker[before].max() > 0.2
    assert pucker[frames_of(phones, 1)[0]] < pucker[before[-1]] < pucker[frames_of(phones, 3)].max()
    # Smooth: no jump between frames bigger than a third of the full /u/ rounding.
    assert np.abs(np.diff(pucker)).max() < 0.34 * pucker.max()
    # Compare with a step function: blending changes weights before the segment starts.
    segs = viseme_track(phones)
    times = frame_times(len(w), FPS)
    b = blend(segs, times)
    start_u = phones[3][0]
    just_before = np.flatnonzero(times < start_u)[-1]
    assert b[just_before, ARKIT_INDEX["mouthPucker"]] > 0.1


def test_jaw_follows_loudness(template, upper):
    phones = seq(("ɑ", 0.3), ("n", 0.08), ("ɑ", 0.3))
    loud = speech_like(phones, loud=0.5)
    audio = loud.copy()
    s, e, _ = phones[1]
    audio[int(s * SR):int(e * SR)] *= 0.05  # the first vowel 26 dB quieter
    w, _, _ = run(template, upper, phones, audio=audio)
    jaw = w[:, ARKIT_INDEX["jawOpen"]]
    assert jaw[frames_of(phones, 3)].max() > 1.3 * jaw[frames_of(phones, 1)].max()


def test_speaker_style_changes_the_face_deterministically(template, upper):
    phones = seq(("ɑ", 0.2), ("i", 0.2), ("u", 0.2))
    rng = np.random.default_rng(5)
    a, b = SpeakerStyle.sample(rng), SpeakerStyle.sample(rng)
    wa, _, _ = run(template, upper, phones, a)
    wb, _, _ = run(template, upper, phones, b)
    assert np.abs(wa - wb).max() > 0.05
    np.testing.assert_array_equal(wa, run(template, upper, phones, a)[0])
    smiley = SpeakerStyle(smile_bias=0.2)
    ws, _, _ = run(template, upper, phones, smiley)
    w0, _, _ = run(template, upper, phones)
    assert (ws[:, ARKIT_INDEX["mouthSmile_L"]] - w0[:, ARKIT_INDEX["mouthSmile_L"]]).mean() > 0.15
    lefty = SpeakerStyle(asymmetry=0.2)
    wl, _, _ = run(template, upper, phones, lefty)
    assert wl[:, ARKIT_INDEX["mouthStretch_L"]].sum() > 1.3 * wl[:, ARKIT_INDEX["mouthStretch_R"]].sum()


def test_blinks_and_brows_follow_capture_statistics(template, upper):
    assert upper.source == "template capture clip"
    assert 0.7 < upper.blink_depth <= 1.0 and 4 <= len(upper.blink_shape) <= 12  # a 130-400 ms blink
    phones = [(0.0, 60.0, "")]
    audio = np.zeros(int(60 * SR), np.float32)
    w, _, _ = run(template, upper, phones, SpeakerStyle(blink_rate=15.0), audio=audio)
    blink = w[:, ARKIT_INDEX["eyeBlink_L"]]
    onsets = np.flatnonzero((blink[1:] > 0.5) & (blink[:-1] <= 0.5))
    assert 7 <= len(onsets) <= 25  # about 15 a minute
    assert (blink > 0.5).mean() < 0.15  # eyes are mostly open
    brow = w[:, ARKIT_INDEX["browInnerUp"]]
    assert brow.std() > 0.005 and np.abs(np.diff(brow)).max() < 0.1  # moves, slowly
    # Upper-face motion does not touch the mouth.
    np.testing.assert_array_equal(w[:, ARKIT_INDEX["mouthPucker"]], 0)


def test_viseme_ids_are_per_frame_classes(template, upper):
    phones = seq(("ʃ", 0.15), ("i", 0.2))
    _, vis, _ = run(template, upper, phones)
    assert vis.dtype == np.int64 and vis.min() >= 0 and vis.max() < len(VISEME_CLASSES)
    assert VISEME_CLASSES[vis[frames_of(phones, 1)[0]]] == "CH" and VISEME_CLASSES[vis[0]] == "sil"
