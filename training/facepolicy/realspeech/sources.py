"""The real recorded speech sources: which Debian packages (pinned versions) hold them, their
licence and attribution, and the parsers that find each utterance's audio, text, language and
speaker in an unpacked package tree.

Every parser takes the text of a file in the source's own format (tested on tiny strings in that
format) or the root of the unpacked packages. An utterance is an `Item`; audio paths are relative
to the unpacked root of the source."""
from __future__ import annotations

import gzip
import re
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Source:
    name: str
    packages: tuple[tuple[str, str], ...]  # (Debian package, version)
    licence: str  # SPDX-like identifier
    attribution: str
    languages: tuple[str, ...]  # espeak-ng voice codes
    default: bool = True  # fetched without being named
    url: str = ""

    @property
    def allowed(self) -> bool:
        return licence_allowed(self.licence)


@dataclass
class Item:
    key: str  # unique within the source, file-name safe
    source: str
    language: str  # espeak-ng voice code
    speaker: str  # source + speaker
    text: str
    audio: str  # path relative to the source's unpacked root
    decoder: str = ""  # ffmpeg input format ('g722') where the file does not say
    extra: dict = field(default_factory=dict)
    person: str = ""  # the human behind the speaker (one person may speak two languages); default the speaker

    def __post_init__(self):
        if not self.person:
            self.person = self.speaker


# Licences whose terms allow training the shipped model: GPL, CC-BY, CC-BY-SA, BSD-like (MIT, ISC).
_ALLOWED = re.compile(r"^(GPL|LGPL|CC-BY(-SA)?-\d|BSD|MIT|ISC|CC0|Apache)", re.I)
_REFUSED = re.compile(r"(-NC|-ND|non-?commercial|freeware|proprietary)", re.I)


def licence_allowed(licence: str) -> bool:
    """True for GPL / CC-BY / CC-BY-SA / BSD-like terms; False for non-commercial, no-derivatives,
    freeware or unknown terms (those need an explicit opt-in)."""
    return bool(_ALLOWED.match(licence.strip())) and not _REFUSED.search(licence)


_TUX_CREDITS = ("descriptive sounds credited in the package's CHANGES.txt: Krasimir Petkov (bg), Kseniya Buraya (be), "
                "Joe Dalton (da), Kiriaki Serafeim (el), Estefanía Ortiz (es), Jacques Chion and PaulK (fr), "
                "Tabbytha (ro), Edwin Veber (ru); number sounds from Schoolsplay, prepared by Caroline Ford")
ASTERISK_VOICES = {  # language -> (folder, espeak-ng voice, person, licence, credit)
    "en": ("en_US_f_Allison", "en-us", "allison-smith", "CC-BY-SA-3.0", "Allison Smith (theivrvoice.com), financed by Digium, Inc."),
    "es": ("es_MX_f_Allison", "es-419", "allison-smith", "CC-BY-SA-3.0", "Allison Smith (theivrvoice.com), financed by Digium, Inc."),
    "fr": ("fr_CA_f_June", "fr", "june-wallack", "CC-BY-SA-3.0",
           "June Wallack (junewallack.com); translated by Clod Patry, Kristopher Lalletti, June Wallack"),
    "it": ("it_IT_m_Carlo", "it", "carlo-flora", "CC-BY-3.0",
           "Carlo Flora (carloflora.com, segreterietelefoniche.it); translated by Silvia Petrin"),
    "ru": ("ru_RU_f_IvrvoiceRU", "ru", "ivrvoice-ru", "CC-BY-3.0", "Maxim Topal (ivrvoice.ru)"),
}
ASTERISK_VERSION = "1.6.1-1"

SOURCES: dict[str, Source] = {
    "tuxpaint": Source(
        "tuxpaint", (("tuxpaint-stamps-default", "2022.06.04-1"),), "GPL-2.0-or-later",
        "Tux Paint Stamps 2022.06.04, © 2002-2022 Bill Kendrick and contributors (" + _TUX_CREDITS + ")",
        ("ro", "es", "ru", "fr", "bg", "el", "be", "ca", "da", "lt", "en-us", "nl", "ml"), url="http://www.tuxpaint.org/"),
    "fillets": Source(
        "fillets", (("fillets-ng-data", "1.0.1-1.1"), ("fillets-ng-data-cs", "1.0.1-1.1"), ("fillets-ng-data-nl", "1.0.1-1.1")),
        "GPL-2.0-only",
        "Fish Fillets - Next Generation data 1.0.1, © ALTAR interactive, Ivo Danihelka, Pavel Danihelka and "
        "contributors (Czech, Dutch and English voices)", ("cs", "nl", "en-gb"), url="http://fillets.sourceforge.net/"),
    **{f"asterisk-{lang}": Source(
        f"asterisk-{lang}", ((f"asterisk-core-sounds-{lang}-g722", ASTERISK_VERSION), (f"asterisk-core-sounds-{lang}", ASTERISK_VERSION)),
        v[3], f"Asterisk core sounds 1.6.1 ({lang}), recorded by {v[4]}", (v[1],),
        url="http://downloads.asterisk.org/pub/telephony/sounds/") for lang, v in ASTERISK_VOICES.items()},
    "festvox-ru": Source(
        "festvox-ru", (("festvox-ru", "0.5+dfsg-6"),), "BSD-like",
        "msu_ru_nsh_clunits, Russian voice for Festival, © 2005 Nickolay V. Shmyrev, all rights reserved; used under "
        "its permission notice (the notice kept, modifications marked, the authors' names not deleted)", ("ru",),
        url="http://sourceforge.net/projects/festlang.berlios"),
}


# ---------------------------------------------------------------- Tux Paint stamp descriptions

TUX_ROOT = "usr/share/tuxpaint/stamps"
TUX_LANGUAGES = {"ro": "ro", "es": "es", "ru": "ru", "fr": "fr", "bg": "bg", "el": "el", "be": "be", "ca": "ca",
                 "da": "da", "lt": "lt", "en": "en-us", "nl": "nl", "ml": "ml"}
# Languages whose number stamps (symbols/math/<digit>) came from Schoolsplay, not the describer.
TUX_SCHOOLSPLAY_NUMBERS = {"bg", "lt", "ro", "ru"}
_TUX_DESC = re.compile(r"^(?P<stamp>.+)_desc(?:_(?P<lang>[a-z]{2,3}(?:_[A-Z]{2})?))?(?:\.ogg)+$")


def parse_tuxpaint_txt(text: str) -> dict[str, str]:
    """A stamp's `<stamp>.txt`: the first line is English, then `LL.utf8=...` lines -> {LL: text}
    ('en' for the first line). Variants like `ca@valencia` keep their full name."""
    out: dict[str, str] = {}
    lines = [ln.strip() for ln in text.lstrip("\ufeff").splitlines()]
    for k, line in enumerate(lines):
        if not line:
            continue
        m = re.match(r"^([A-Za-z_@]+)\.utf8=(.*)$", line)
        if m:
            out[m.group(1)] = m.group(2).strip()
        elif k == 0 or "en" not in out:
            out.setdefault("en", line)
    return {k: v for k, v in out.items() if v}


def tuxpaint_items(root: Path) -> list[Item]:
    base = root / TUX_ROOT
    items = []
    for ogg in sorted(base.rglob("*_desc*.ogg")):
        m = _TUX_DESC.match(ogg.name)
        if not m:
            continue
        lang = m.group("lang") or "en"
        if lang not in TUX_LANGUAGES:
            continue
        txt = ogg.with_name(m.group("stamp") + ".txt")
        if not txt.is_file():
            continue
        texts = parse_tuxpaint_txt(txt.read_text(encoding="utf-8", errors="replace"))
        if lang not in texts:
            continue
        rel = ogg.relative_to(root).as_posix()
        stamp = ogg.relative_to(base).with_name(m.group("stamp")).as_posix()
        speaker = f"tuxpaint-{lang}"
        if lang in TUX_SCHOOLSPLAY_NUMBERS and re.fullmatch(r"symbols/math/\d+", stamp):
            speaker += "-numbers"
        items.append(Item(key=safe_key(f"{lang}-{stamp}"), source="tuxpaint", language=TUX_LANGUAGES[lang], speaker=speaker,
                          text=texts[lang], audio=rel))
    return items


# ---------------------------------------------------------------- Fish Fillets dialogs

FILLETS_ROOT = "usr/share/games/fillets-ng"
FILLETS_LANGUAGES = {"cs": "cs", "nl": "nl", "en": "en-gb"}
_LUA_STRING = r'"(?:[^"\\]|\\.)*"|\'(?:[^\'\\]|\\.)*\'|\[(?P<eq>=*)\[.*?\](?P=eq)\]'
_LUA_CALL = re.compile(r"\b(dialogId|dialogStr)\s*\(\s*((?:(?:" + _LUA_STRING + r")\s*,?\s*)*)\)", re.S)
_LUA_ARG = re.compile(_LUA_STRING, re.S)
_LUA_ESCAPES = {"n": "\n", "t": "\t", "\\": "\\", '"': '"', "'": "'", "\n": "\n"}


def _lua_unquote(s: str) -> str:
    if s.startswith("["):
        return s[s.index("[", 1) + 1:s.rindex("]", 0, -1)]
    body = s[1:-1]
    return re.sub(r"\\(.)", lambda m: _LUA_ESCAPES.get(m.group(1), m.group(1)), body, flags=re.S)


def parse_fillets_dialogs(lua: str) -> list[tuple[str, str, str, str | None]]:
    """A level's `dialogs_<lang>.lua` -> [(dialog id, speaker role, English text, translated text
    or None)]. `dialogId(id, role, english)` opens a line; a `dialogStr(text)` after it gives the
    translation (the English file has none)."""
    out: list[list] = []
    for m in _LUA_CALL.finditer(lua):
        args = [_lua_unquote(a.group(0)) for a in _LUA_ARG.finditer(m.group(2))]
        if m.group(1) == "dialogId" and len(args) >= 3:
            out.append([args[0], args[1], args[2], None])
        elif m.group(1) == "dialogStr" and args and out and out[-1][3] is None:
            out[-1][3] = args[0]
    return [tuple(x) for x in out]


def fillets_role(role: str) -> str:
    return role[5:] if role.startswith("font_") else role


def fillets_items(root: Path) -> list[Item]:
    base = root / FILLETS_ROOT
    items = []
    for lang, voice in FILLETS_LANGUAGES.items():
        for lua in sorted((base / "script").glob(f"*/dialogs_{lang}.lua")):
            level = lua.parent.name
            for did, role, english, translated in parse_fillets_dialogs(lua.read_text(encoding="utf-8", errors="replace")):
                text = english if lang == "en" else translated
                role = fillets_role(role)
                # Lines without a speaker or spoken by both fish at once are not one speaker's speech.
                if not text or not role or role == "both":
                    continue
                ogg = base / "sound" / level / lang / f"{did}.ogg"
                if not ogg.is_file():
                    continue
                items.append(Item(key=safe_key(f"{lang}-{level}-{did}"), source="fillets", language=voice,
                                  speaker=f"fillets-{lang}-{role}", text=text, audio=ogg.relative_to(root).as_posix()))
    return items


# ---------------------------------------------------------------- Asterisk core prompts

def parse_asterisk_texts(text: str) -> dict[str, str]:
    """`core-sounds-LL.txt`: `name: text` lines (`;` comments) -> {name: text}. Notes in brackets
    ('[this is a simple beep tone]', '<beep ascending>', '(simple tone sound plays)', '(emphase)')
    describe the recording rather than say it and are removed (a few spoken asides go with them);
    a prompt with nothing else, and the silence files, are left out."""
    out = {}
    for line in text.lstrip("\ufeff").splitlines():
        line = line.strip()
        if not line or line.startswith(";") or ":" not in line:
            continue
        name, _, said = line.partition(":")
        name = name.strip()
        said = re.sub(r"\[[^\]]*\]|<[^>]*>|\([^)]*\)", " ", said).strip()
        if name and not name.startswith("silence/") and re.search(r"\w", said):
            out[name] = " ".join(said.split())
    return out


def asterisk_items(root: Path, lang: str) -> list[Item]:
    folder, voice, person, _, _ = ASTERISK_VOICES[lang]
    doc = root / f"usr/share/doc/asterisk-core-sounds-{lang}/core-sounds-{lang}.txt.gz"
    texts = parse_asterisk_texts(gzip.open(doc, "rt", encoding="utf-8", errors="replace").read())
    sounds = root / "usr/share/asterisk/sounds" / folder
    items = []
    for name, text in sorted(texts.items()):
        f = sounds / f"{name}.g722"
        if f.is_file():
            items.append(Item(key=safe_key(name), source=f"asterisk-{lang}", language=voice, speaker=f"asterisk-{lang}-{person.split('-')[0]}",
                              person=person, text=text, audio=f.relative_to(root).as_posix(), decoder="g722"))
    return items


# ---------------------------------------------------------------- festvox-ru

FESTVOX_ROOT = "usr/share/festival/voices/russian/msu_ru_nsh_clunits"
# The msu_ru phone set (festvox/msu_ru_nsh_phoneset.scm) in IPA: doubled consonants are soft.
FESTVOX_RU_TO_IPA = {
    "pau": "", "ii": "i", "yy": "ɨ", "uu": "u", "ee": "e", "oo": "o", "aa": "a",
    "a": "ɐ", "e": "e", "i": "ɪ", "y": "ɨ", "u": "ʊ", "ae": "ə", "ay": "ɪ", "ur": "ʊ",
    "p": "p", "pp": "pʲ", "b": "b", "bb": "bʲ", "t": "t", "tt": "tʲ", "d": "d", "dd": "dʲ", "k": "k", "kk": "kʲ",
    "g": "ɡ", "gg": "ɡʲ", "c": "ts", "ch": "tɕ", "f": "f", "ff": "fʲ", "v": "v", "vv": "vʲ", "s": "s", "ss": "sʲ",
    "z": "z", "zz": "zʲ", "sh": "ʂ", "sch": "ɕː", "zh": "ʐ", "h": "x", "hh": "xʲ", "m": "m", "mm": "mʲ", "n": "n",
    "nn": "nʲ", "l": "ɫ", "ll": "lʲ", "r": "r", "rr": "rʲ", "j": "j",
}


def parse_festvox_txt_done(text: str) -> dict[str, str]:
    """`etc/txt.done.data`: `( ru_0001 "text" )` lines -> {utterance: text}; '+' marks stress in the
    text and is removed (espeak-ng would read it as a word)."""
    out = {}
    for m in re.finditer(r'\(\s*(\S+)\s+"((?:[^"\\]|\\.)*)"\s*\)', text):
        out[m.group(1)] = " ".join(m.group(2).replace("+", "").replace('\\"', '"').split())
    return out


def parse_festvox_lab(text: str) -> list[tuple[float, float, str]]:
    """An xwaves `.lab` (header up to '#', then `end_time colour phone`) -> [(start, end, phone)]
    in the voice's own phone symbols."""
    lines = text.splitlines()
    if "#" in [ln.strip() for ln in lines]:
        lines = lines[[ln.strip() for ln in lines].index("#") + 1:]
    out, t = [], 0.0
    for line in lines:
        parts = line.split()
        if len(parts) < 3:
            continue
        end = float(parts[0])
        out.append((t, end, parts[2]))
        t = end
    return out


def festvox_lab_ipa(phones: list[tuple[float, float, str]]) -> list[tuple[float, float, str]]:
    unknown = sorted({p for _, _, p in phones if p not in FESTVOX_RU_TO_IPA})
    if unknown:
        raise ValueError(f"festvox-ru labels use phones {unknown} that FESTVOX_RU_TO_IPA does not map")
    return [(s, e, FESTVOX_RU_TO_IPA[p]) for s, e, p in phones]


def festvox_items(root: Path) -> list[Item]:
    base = root / FESTVOX_ROOT
    texts = parse_festvox_txt_done((base / "etc/txt.done.data").read_text(encoding="utf-8", errors="replace"))
    items = []
    for utt, text in sorted(texts.items()):
        wav = base / "wav" / f"{utt}.wav"
        if not wav.is_file():
            continue
        lab = base / "lab" / f"{utt}.lab"
        extra = {"lab": lab.relative_to(root).as_posix()} if lab.is_file() else {}
        items.append(Item(key=safe_key(utt), source="festvox-ru", language="ru", speaker="festvox-ru-nsh", text=text,
                          audio=wav.relative_to(root).as_posix(), extra=extra))
    return items


def safe_key(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name.replace("/", "_")).strip("_")


def source_items(name: str, root: Path) -> list[Item]:
    """Every utterance of source `name` in its unpacked tree `root`."""
    if name == "tuxpaint":
        return tuxpaint_items(root)
    if name == "fillets":
        return fillets_items(root)
    if name.startswith("asterisk-"):
        return asterisk_items(root, name.split("-", 1)[1])
    if name == "festvox-ru":
        return festvox_items(root)
    raise ValueError(f"unknown source {name!r}; expected one of {', '.join(SOURCES)}")


def select_sources(names: list[str] | None = None, allow_licences: bool = False) -> list[Source]:
    """The sources to build: the named ones (default: every default source). A source whose
    licence is not GPL / CC-BY / CC-BY-SA / BSD-like is refused unless `allow_licences`."""
    chosen = [SOURCES[n] for n in SOURCES if SOURCES[n].default] if not names else []
    for n in names or []:
        if n not in SOURCES:
            raise ValueError(f"unknown source {n!r}; expected one of {', '.join(SOURCES)}")
        chosen.append(SOURCES[n])
    refused = [s for s in chosen if not s.allowed]
    if refused and not allow_licences:
        raise PermissionError("; ".join(f"source {s.name} is licensed {s.licence}, which does not allow training the "
                                        "shipped model" for s in refused) + " (pass --allow-licence to include it anyway)")
    return chosen
