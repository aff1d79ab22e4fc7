"""The real-speech corpus: source parsers on tiny strings in each source's format, conversion,
the licence filter, splits, resumability and interrupted runs (no network, no apt-get)."""
from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
import soundfile as sf
from facepolicy.realspeech import align as ralign
from facepolicy.realspeech import build as rbuild
from facepolicy.realspeech import convert as rconvert
from facepolicy.realspeech import sources as rsources
from facepolicy.realspeech.sources import (FESTVOX_ROOT, Source, festvox_lab_ipa, licence_allowed, parse_asterisk_texts,
                                           parse_festvox_lab, parse_festvox_txt_done, parse_fillets_dialogs,
                                           parse_tuxpaint_txt, select_sources, tuxpaint_items)

needs_ffmpeg = pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg not installed")
SR = 16000


def test_parse_tuxpaint_txt():
    txt = ("A US 1 cent piece ($.01) called a penny.\nbe.utf8=1 цэнт ЗША ($0.01) завецца пені.\n"
           "ca.utf8=Una moneda d’un cèntim.\nca@valencia.utf8=Una moneda.\nen_GB.utf8=A US 1 cent piece.\nfr.utf8=\n")
    t = parse_tuxpaint_txt(txt)
    assert t["en"] == "A US 1 cent piece ($.01) called a penny."
    assert t["be"].startswith("1 цэнт") and t["ca"] == "Una moneda d’un cèntim." and t["ca@valencia"] == "Una moneda."
    assert "fr" not in t  # empty translations are no text


def _tone(seconds: float, sr: int, lead: float = 0.0, tail: float = 0.0, channels: int = 1) -> np.ndarray:
    t = np.arange(int(seconds * sr)) / sr
    x = 0.3 * np.sin(2 * np.pi * 220 * t) * (0.6 + 0.4 * np.sin(2 * np.pi * 3 * t))
    x = np.concatenate([np.zeros(int(lead * sr)), x, np.zeros(int(tail * sr))]).astype(np.float32)
    return np.stack([x] * channels, 1) if channels > 1 else x


def test_tuxpaint_items_languages_speakers_and_odd_names(tmp_path):
    d = tmp_path / rsources.TUX_ROOT / "animals" / "cat"
    d.mkdir(parents=True)
    (d / "cat.txt").write_text("A cat.\nro.utf8=O pisică.\nda.utf8=En kat.\nde.utf8=Eine Katze.\n")
    for name in ("cat_desc.ogg", "cat_desc_ro.ogg", "cat_desc_da.ogg.ogg", "cat_desc_de.ogg", "cat_desc_ml.ogg"):
        sf.write(d / name, _tone(0.5, 44100, channels=2), 44100, format="OGG", subtype="VORBIS")
    m = tmp_path / rsources.TUX_ROOT / "symbols" / "math"
    m.mkdir(parents=True)
    (m / "1.txt").write_text("One.\nro.utf8=Unu.\n")
    sf.write(m / "1_desc_ro.ogg", _tone(0.5, 44100), 44100, format="OGG", subtype="VORBIS")
    items = {i.key: i for i in tuxpaint_items(tmp_path)}
    # de is not a recorded language; ml has no text in this stamp.
    assert set(items) == {"en-animals_cat_cat", "ro-animals_cat_cat", "da-animals_cat_cat", "ro-symbols_math_1"}
    assert items["en-animals_cat_cat"].language == "en-us" and items["en-animals_cat_cat"].text == "A cat."
    assert items["ro-animals_cat_cat"].speaker == "tuxpaint-ro" and items["ro-animals_cat_cat"].text == "O pisică."
    assert items["da-animals_cat_cat"].audio.endswith("cat_desc_da.ogg.ogg")
    assert items["ro-symbols_math_1"].speaker == "tuxpaint-ro-numbers"  # Schoolsplay's number recordings


def test_parse_fillets_dialogs():
    lua = ('\ndialogId("vit-hs-vitejteA", "font_statue", "Welcome to the city.")\n'
           'dialogStr("Vítejte v nejkrásnějším městě.")\n\n-- Random text\n'
           'dialogId("kd-m-obr", "font_small", "Let \\"him\\" out?")\ndialogStr(\n"Pustíš ven toho obra? Pohne ocelí, no a?")\n'
           'dialogId("laser", "", "")\n'
           "dialogId('x-1', 'font_big', 'It\\'s mine.')\n")
    rows = parse_fillets_dialogs(lua)
    assert rows[0] == ("vit-hs-vitejteA", "font_statue", "Welcome to the city.", "Vítejte v nejkrásnějším městě.")
    assert rows[1] == ("kd-m-obr", "font_small", 'Let "him" out?', "Pustíš ven toho obra? Pohne ocelí, no a?")
    assert rows[2] == ("laser", "", "", None)
    assert rows[3] == ("x-1", "font_big", "It's mine.", None)  # the English file: no dialogStr
    assert rsources.fillets_role("font_small") == "small"


def test_parse_asterisk_texts():
    txt = ("\ufeff; Core Asterisk Sounds in English\n\nactivated: Activated.\nbeep: [this is a simple beep tone]\n"
           "digits/h-50: quincuagésimo\nat-tone-time-exactly: At the sound of the tone, the time will be exactly...\n"
           "conf-x: Press 1  to mute. [pause] Press 2.\nconfbridge-join: <beep ascending>\nsilence/1: (1 second of silence)\n"
           "vm-intro: Please leave your message after the tone. (simple tone sound plays)\nsilence/2: x\n")
    t = parse_asterisk_texts(txt)
    assert t == {"activated": "Activated.", "digits/h-50": "quincuagésimo",
                 "at-tone-time-exactly": "At the sound of the tone, the time will be exactly...",
                 "conf-x": "Press 1 to mute. Press 2.", "vm-intro": "Please leave your message after the tone."}
    assert rsources.safe_key("digits/h-50") == "digits_h-50"


def test_parse_festvox_text_and_labels():
    txt = ('( ru_0001 "Корреспондент, американской газеты." )\n'
           '( ru_0002 "Она завела, прядь волнистых вол+ос за ухо." )\n')
    t = parse_festvox_txt_done(txt)
    assert t["ru_0002"] == "Она завела, прядь волнистых волос за ухо."  # '+' stress marks removed
    lab = "separator ;\nnfields 1\n#\n0.51200 125 pau\n0.60200 125 e\n0.76200 125 gg\n0.82200 125 ii\n"
    ph = parse_festvox_lab(lab)
    assert ph == [(0.0, 0.512, "pau"), (0.512, 0.602, "e"), (0.602, 0.762, "gg"), (0.762, 0.822, "ii")]
    assert [p for _, _, p in festvox_lab_ipa(ph)] == ["", "e", "ɡʲ", "i"]
    with pytest.raises(ValueError, match="xx"):
        festvox_lab_ipa([(0.0, 0.1, "xx")])


def test_licence_filter_and_source_selection(monkeypatch):
    for ok in ("GPL-2.0-or-later", "GPL-2.0-only", "CC-BY-SA-3.0", "CC-BY-3.0", "BSD-like", "MIT"):
        assert licence_allowed(ok), ok
    for bad in ("CC-BY-NC-SA-2.5", "CC-BY-ND-4.0", "freeware", "proprietary", "unknown"):
        assert not licence_allowed(bad), bad
    assert all(s.allowed for s in select_sources())  # every default source may train the shipped model
    assert {s.name for s in select_sources()} == {"tuxpaint", "fillets", "festvox-ru"} | {f"asterisk-{x}" for x in
                                                                                         ("en", "es", "fr", "it", "ru")}
    nc = Source("nc", (("uqm-voice", "0.8.0+deb-1"),), "CC-BY-NC-SA-2.5", "Ur-Quan Masters voices", ("en-us",), default=False)
    monkeypatch.setitem(rsources.SOURCES, "nc", nc)
    assert "nc" not in {s.name for s in select_sources()}  # never by default
    with pytest.raises(PermissionError, match="CC-BY-NC-SA-2.5"):
        select_sources(["nc"])
    assert [s.name for s in select_sources(["nc"], allow_licences=True)] == ["nc"]
    with pytest.raises(ValueError, match="unknown source"):
        select_sources(["nope"])


@needs_ffmpeg
def test_decode_ogg_and_g722_to_16k_mono(tmp_path):
    ogg = tmp_path / "x.ogg"
    sf.write(ogg, _tone(1.0, 44100, channels=2), 44100, format="OGG", subtype="VORBIS")
    a = rconvert.decode(ogg)
    assert a.dtype == np.float32 and a.ndim == 1 and abs(len(a) - SR) < 50
    b = rconvert.decode_ffmpeg(ogg)  # the ffmpeg path gives the same audio
    assert abs(len(b) - len(a)) < 50
    wav = tmp_path / "x.wav"
    sf.write(wav, _tone(1.0, SR), SR)
    g722 = tmp_path / "x.g722"
    subprocess.run(["ffmpeg", "-nostdin", "-v", "error", "-i", str(wav), "-ar", "16000", "-acodec", "g722", "-f", "g722",
                    str(g722)], check=True)
    c = rconvert.decode(g722, "g722")
    assert abs(len(c) - SR) < 200 and 0.1 < np.abs(c).max() < 1.0
    with pytest.raises(rconvert.ConversionError, match="could not decode"):
        (tmp_path / "bad.ogg").write_bytes(b"not audio")
        rconvert.decode(tmp_path / "bad.ogg")


def test_trim_silence_only_at_the_ends_and_level():
    x = np.concatenate([np.zeros(2 * SR), _tone(0.5, SR), np.zeros(SR), _tone(0.5, SR), np.zeros(3 * SR)]).astype(np.float32)
    y, cut0, cut1 = rconvert.trim_silence(x, SR)
    assert cut0 == pytest.approx(2 - rconvert.MARGIN_S, abs=0.03) and cut1 == pytest.approx(3 - rconvert.MARGIN_S, abs=0.03)
    assert len(y) / SR == pytest.approx(2.0 + 2 * rconvert.MARGIN_S, abs=0.05)  # the 1 s pause inside is kept
    z = rconvert.normalize_level(y, 1)
    active = np.abs(z) > 0.01 * np.abs(z).max()
    assert -27.1 < 20 * np.log10(np.sqrt(np.mean(z[active] ** 2))) < -20.9


def test_english_words_for_the_dictionary_aligner():
    assert ralign.english_words("Dial 500, or 1234 then #.") == "Dial five hundred , or one two three four then pound ."
    assert ralign.english_words("a 28.8 kilobit modem, press *") == "a twenty eight point eight kilobit modem, press star"
    assert ralign.english_number(42) == "forty two" and ralign.english_number(119) == "one hundred nineteen"
    assert ralign.aligner_for("en-gb", "auto", False) == "pocketsphinx"
    assert ralign.aligner_for("cs", "auto", False) is None and ralign.aligner_for("cs", "auto", True) == "project"
    assert ralign.aligner_for("cs", "pocketsphinx", True) is None


def test_splits_keep_persons_whole_and_hold_out_languages():
    spk = {
        "asterisk-en-allison": {"language": "en-us", "person": "allison", "seconds": 1500},
        "asterisk-es-allison": {"language": "es-419", "person": "allison", "seconds": 1500},
        "tuxpaint-en": {"language": "en-us", "person": "tuxpaint-en", "seconds": 40},
        "fillets-en-small": {"language": "en-gb", "person": "fillets-en-small", "seconds": 200},
        "fillets-en-big": {"language": "en-gb", "person": "fillets-en-big", "seconds": 150},
        "tuxpaint-es": {"language": "es", "person": "tuxpaint-es", "seconds": 900},
        "asterisk-it-carlo": {"language": "it", "person": "carlo", "seconds": 1500},
        "tuxpaint-bg": {"language": "bg", "person": "tuxpaint-bg", "seconds": 1200},
        "tuxpaint-bg-numbers": {"language": "bg", "person": "tuxpaint-bg-numbers", "seconds": 10},
        "tuxpaint-ro": {"language": "ro", "person": "tuxpaint-ro", "seconds": 1200},
        **{f"fillets-cs-r{k}": {"language": "cs", "person": f"fillets-cs-r{k}", "seconds": 60.0 * k} for k in range(1, 9)},
        "fillets-cs-big": {"language": "cs", "person": "fillets-cs-big", "seconds": 2400},
        "fillets-cs-small": {"language": "cs", "person": "fillets-cs-small", "seconds": 2400},
    }
    splits = rbuild.assign_real_splits(spk, ["it", "bg"])
    assert splits["asterisk-en-allison"] == splits["asterisk-es-allison"] == "train"  # one person, one split
    for sid in ("asterisk-it-carlo", "tuxpaint-bg", "tuxpaint-bg-numbers"):
        assert splits[sid] == "test"  # held-out languages: nothing in train or val
    assert splits["tuxpaint-ro"] == "train"  # a language's only speaker stays in training
    assert splits["tuxpaint-es"] == "test"  # es: Allison is in train already, her share keeps train at half
    assert {splits["tuxpaint-en"], splits["fillets-en-big"]} == {"test"}  # smallest first, until 60 s and 10 %
    cs = {k: v for k, v in splits.items() if k.startswith("fillets-cs")}
    assert cs["fillets-cs-big"] == cs["fillets-cs-small"] == "train"
    assert "test" in cs.values() and "val" in cs.values()
    for lang in ("en", "es", "cs", "ro"):  # train keeps at least half of every language that is not held out
        sec = {s: spk[k]["seconds"] for k, s in splits.items() if spk[k]["language"].split("-")[0] == lang}
        tot = sum(spk[k]["seconds"] for k in spk if spk[k]["language"].split("-")[0] == lang)
        train = sum(spk[k]["seconds"] for k, s in splits.items() if s == "train" and spk[k]["language"].split("-")[0] == lang)
        assert train >= 0.5 * tot, (lang, sec)


# ------------------------------------------------------------------ a whole small run, resumed and interrupted

def _fake_festvox(cache, n=3):
    """A festvox-ru tree with n short recordings, unpacked as fetch would leave it (no apt-get)."""
    source = rsources.SOURCES["festvox-ru"]
    root = cache / "unpacked" / source.name
    base = root / FESTVOX_ROOT
    (base / "wav").mkdir(parents=True)
    (base / "lab").mkdir()
    (base / "etc").mkdir()
    lines = []
    for k in range(n):
        utt = f"ru_{k + 1:04d}"
        sf.write(base / "wav" / f"{utt}.wav", _tone(0.8 + 0.1 * k, SR, lead=0.3, tail=0.3), SR, subtype="PCM_16")
        (base / "lab" / f"{utt}.lab").write_text("#\n0.3 125 pau\n0.5 125 m\n0.9 125 aa\n1.4 125 pau\n")
        lines.append(f'( {utt} "Мама {k}." )')
    (base / "etc" / "txt.done.data").write_text("\n".join(lines) + "\n")
    (root / ".complete").write_text("\n".join(f"{p}={v}" for p, v in source.packages))
    return source, root


class _StubAligner:
    def __init__(self, identity="stub 1"):
        self.calls = 0
        self.identity = identity

    def __call__(self, audio, sr, text, language):
        self.calls += 1
        d = len(audio) / sr
        return [(0.0, 0.3, ""), (0.3, 0.5, "m"), (0.5, 0.9, "a"), (0.9, d, "")]


def test_whole_run_resumes_and_builds_a_corpus_dataset(tmp_path, monkeypatch):
    from facepolicy.datasets import open_dataset
    from facepolicy.realspeech.fetch import fetch

    cache = tmp_path / "cache"
    source, root = _fake_festvox(cache)
    assert fetch(source, cache) == root  # unpacked already: no download
    recs = rconvert.convert_source(source, root, cache, log=lambda m: None)
    assert len(recs) == 3 and all(r["licence"] == "BSD-like" and r["attribution"] for r in recs)
    folder = rconvert.converted_dir(source, cache)
    wav = folder / "ru_0001.wav"
    info = sf.info(wav)
    assert info.samplerate == SR and info.channels == 1 and info.subtype == "FLOAT"
    assert (folder / "labels" / "ru_0001.lab").is_file()
    mtime = wav.stat().st_mtime_ns
    messages = []
    assert rconvert.convert_source(source, root, cache, log=messages.append) == recs  # second run: nothing to do
    assert wav.stat().st_mtime_ns == mtime and "already" in messages[0]

    stub = _StubAligner()
    al = ralign.align_source(source, cache, "project", recs, stub, log=lambda m: None)
    assert stub.calls == 3 and len(al["phones"]) == 3
    ralign.align_source(source, cache, "project", recs, stub, log=lambda m: None)
    assert stub.calls == 3  # aligned already
    class Dying(_StubAligner):
        def __call__(self, *a):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):  # a re-alignment cut short keeps the old alignments
        ralign.align_source(source, cache, "project", recs, Dying("stub 2"), log=lambda m: None)
    assert ralign.load_alignments(cache, "project", source)["identity"] == "stub 1"
    newer = _StubAligner("stub 2")  # a retrained aligner: its alignments replace the old ones
    assert ralign.align_source(source, cache, "project", recs, newer, log=lambda m: None)["identity"] == "stub 2"
    assert newer.calls == 3

    monkeypatch.setattr(rbuild, "project_aligner_available", lambda: True)
    out = tmp_path / "corpus-real"
    m = rbuild.build(out, [source], cache, aligner="project", log=lambda m: None)
    assert m["format"] == "facepolicy-corpus" and m["counts"]["sequences"] == 3
    assert m["sources"]["festvox-ru"]["licence"] == "BSD-like" and m["alignment"] == {"ru": "project"}
    assert "msu_ru_nsh" in (out / "NOTICE").read_text() and "BSD-like" in rbuild.notice_text(m)
    assert not (tmp_path / "corpus-real.partial").exists()
    ds = open_dataset(out)
    sid = ds.ids(m["voices"][0]["split"])[0]
    seq = ds[sid]
    assert seq.audio.dtype == np.float32 and seq.vertices.shape[1:] == ds.template.shape
    w, data = ds.weights(sid)
    assert [str(p) for p in data["ref_phone"]] == ["", "m", "a", ""]
    before = (out / "manifest.json").stat().st_mtime_ns
    messages = []
    assert rbuild.build(out, [source], cache, aligner="project", log=messages.append)["inputs"] == m["inputs"]
    assert "up to date" in messages[0] and (out / "manifest.json").stat().st_mtime_ns == before  # nothing redone
    with pytest.raises(FileExistsError, match="--force"):  # other settings: only with --force
        rbuild.build(out, [source], cache, aligner="project", seed=1, log=lambda m: None)
    assert rbuild.build(out, [source], cache, aligner="project", seed=1, replace=True, log=lambda m: None)["seed"] == 1


def test_interrupted_runs_leave_nothing_half_written_and_resume(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    source, root = _fake_festvox(cache)
    real_decode = rconvert.decode
    calls = {"n": 0}

    def dying_decode(path, decoder=""):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real_decode(path, decoder)

    monkeypatch.setattr(rconvert, "decode", dying_decode)
    with pytest.raises(KeyboardInterrupt):
        rconvert.convert_source(source, root, cache, log=lambda m: None)
    final = rconvert.converted_dir(source, cache)
    partial = final.with_name(final.name + ".partial")
    assert not final.exists() and rconvert.load_records(source, cache) is None
    assert sorted(p.name for p in partial.iterdir()) == ["ru_0001.wav"]  # complete files only, no temporaries
    monkeypatch.setattr(rconvert, "decode", real_decode)
    recs = rconvert.convert_source(source, root, cache, log=lambda m: None)
    assert len(recs) == 3 and final.is_dir() and not partial.exists()

    # An alignment cut off mid-line resumes after its last complete line.
    stub = _StubAligner()
    path = ralign.aligned_path(cache, "project", source)
    part = path.with_name(path.name.replace(".json", ".jsonl.partial"))
    part.parent.mkdir(parents=True)
    part.write_text(json.dumps({"id": "ru_0001", "phones": [[0.0, 1.0, ""]]}) + "\n" + '{"id": "ru_0002", "pho')
    part.with_name(part.name + ".identity").write_text(stub.identity)
    al = ralign.align_source(source, cache, "project", recs, stub, log=lambda m: None)
    assert stub.calls == 2 and set(al["phones"]) == {"ru_0001", "ru_0002", "ru_0003"} and not part.exists()

    # A build that fails midway leaves no corpus folder behind.
    monkeypatch.setattr(rbuild, "project_aligner_available", lambda: True)
    import facepolicy.animation as anim

    def broken(*a, **k):
        raise RuntimeError("interrupted")

    monkeypatch.setattr(anim, "animate", broken)
    out = tmp_path / "corpus-real"
    with pytest.raises(RuntimeError, match="interrupted"):
        rbuild.build(out, [source], cache, aligner="project", log=lambda m: None)
    assert not out.exists()


def test_missing_tools_and_sources_are_clear_errors(tmp_path, monkeypatch):
    from facepolicy.realspeech import fetch as rfetch
    from facepolicy.realspeech import phones as rphones

    monkeypatch.setattr(rfetch.shutil, "which", lambda name: None)
    with pytest.raises(rfetch.ToolMissing, match="Debian package ffmpeg"):
        rfetch.require_tool("ffmpeg")
    with pytest.raises(rfetch.ToolMissing, match="apt-get"):  # nothing cached: the download needs apt-get
        rfetch.fetch(rsources.SOURCES["festvox-ru"], tmp_path)
    monkeypatch.setattr(rphones.shutil, "which", lambda name: None)
    with pytest.raises(rphones.PhonemizerUnavailable, match="espeak-ng"):
        rphones.espeak_program()
    with pytest.raises(FileNotFoundError, match="realspeech convert"):
        ralign.align_sources([rsources.SOURCES["festvox-ru"]], tmp_path)


def test_failed_alignments_are_kept_and_retried_on_request(tmp_path):
    cache = tmp_path / "cache"
    source, root = _fake_festvox(cache, n=2)
    recs = rconvert.convert_source(source, root, cache, log=lambda m: None)

    def failing(audio, sr, text, language):
        raise RuntimeError("no luck")

    failing.identity = "stub 1"  # the same aligner as the stub below

    al = ralign.align_source(source, cache, "project", recs, failing, log=lambda m: None)
    assert set(al["failed"]) == {"ru_0001", "ru_0002"} and "no luck" in al["failed"]["ru_0001"]
    stub = _StubAligner()
    assert ralign.align_source(source, cache, "project", recs, stub, log=lambda m: None)["failed"] and stub.calls == 0
    al = ralign.align_source(source, cache, "project", recs, stub, log=lambda m: None, retry_failed=True)
    assert stub.calls == 2 and not al["failed"] and set(al["phones"]) == {"ru_0001", "ru_0002"}


def test_arpabet_for_words_the_dictionary_lacks():
    assert ralign.arpabet_of(["ʌ", "n", "m", "j", "uː", "t"]) == ["AH", "N", "M", "Y", "UW", "T"]
    assert ralign.arpabet_of(["k", "ɑːɹ"]) == ["K", "AA", "R"]  # r-coloured vowel split
    assert ralign.arpabet_of(["ʁ"]) is None
