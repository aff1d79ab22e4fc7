"""espeak-ng through libespeak-ng: audio plus a phoneme event (IPA, sample position) for every
phone. One engine instance per process (the library keeps global state)."""
from __future__ import annotations

import ctypes
import ctypes.util
import unicodedata
import zlib
from functools import lru_cache

import numpy as np

from .base import EngineUnavailable, Phones, Speech, SynthesisError, Voice, call_in_fresh_fork, fill_gaps, pcm16_to_float
from .timing import move_stop_onsets

AUDIO_OUTPUT_SYNCHRONOUS = 2
INITIALIZE_PHONEME_EVENTS, INITIALIZE_PHONEME_IPA, INITIALIZE_DONT_EXIT = 0x0001, 0x0002, 0x8000
POS_CHARACTER, CHARS_UTF8 = 1, 1
EVENT_END_LIST, EVENT_PHONEME, EVENT_END, EVENT_MSG_TERMINATED = 0, 7, 5, 6
PARAM_RATE, PARAM_PITCH, PARAM_RANGE = 1, 3, 4


@lru_cache(maxsize=1)
def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")


class _EventId(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]


class _Event(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint), ("text_position", ctypes.c_int),
                ("length", ctypes.c_int), ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", _EventId)]


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(_Event))


def phones_from_events(events: list[tuple[int, str]], n_samples: int, sample_rate: int) -> Phones:
    """(sample position, IPA) phoneme events -> (start, end, phone) segments covering the audio.
    Each phone lasts until the next event; espeak reports pauses as empty strings."""
    # '(en)'-style events mark a switch of language inside the text, not a sound.
    events = [(pos, ipa) for pos, ipa in events if not (ipa.startswith("(") and ipa.endswith(")"))]
    phones: Phones = []
    for k, (pos, ipa) in enumerate(events):
        end = events[k + 1][0] if k + 1 < len(events) else n_samples
        if end > pos:
            phone = unicodedata.normalize("NFC", ipa.strip().replace("ˈ", "").replace("ˌ", ""))
            phones.append((pos / sample_rate, end / sample_rate, phone))
    return fill_gaps(phones, n_samples / sample_rate)


class EspeakEngine:
    name = "espeak"

    def __init__(self):
        path = ctypes.util.find_library("espeak-ng") or "libespeak-ng.so.1"
        try:
            self.lib = ctypes.CDLL(path)
        except OSError:
            raise EngineUnavailable("libespeak-ng not found: install the Debian packages espeak-ng and libespeak-ng1") from None
        self.sample_rate = self.lib.espeak_Initialize(
            AUDIO_OUTPUT_SYNCHRONOUS, 0, None, INITIALIZE_PHONEME_EVENTS | INITIALIZE_PHONEME_IPA | INITIALIZE_DONT_EXIT)
        if self.sample_rate <= 0:
            raise EngineUnavailable("libespeak-ng failed to initialise (espeak-ng-data missing?): reinstall espeak-ng-data")
        self._chunks: list[np.ndarray] = []
        self._events: list[tuple[int, str]] = []
        self._callback = _CALLBACK(self._on_audio)  # keep a reference: the library calls it later
        self.lib.espeak_SetSynthCallback(self._callback)
        self.lib.espeak_Synth.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int, ctypes.c_uint,
                                          ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p]

    def _on_audio(self, wav, n, events) -> int:
        if n > 0:
            self._chunks.append(np.ctypeslib.as_array(wav, shape=(n,)).copy())
        i = 0
        while events[i].type != EVENT_END_LIST:
            e = events[i]
            if e.type == EVENT_PHONEME:
                self._events.append((int(e.sample), e.id.string.decode("utf-8", "replace")))
            i += 1
        return 0

    def synthesize(self, text: str, voice: Voice) -> Speech:
        """Synthesize in a forked child. libespeak-ng carries waveform state (glottal phase, noise
        generator) from one utterance to the next, so the same text came out a few samples
        different depending on what was said before; a child forked from the never-used engine
        always starts from the same state, which makes the corpus reproducible (~40 ms a call)."""
        def in_child() -> Speech:
            # Breathy variants draw noise from libc's rand(), whose state is whatever this process
            # did before: seed it from the utterance itself.
            _libc().srand(zlib.crc32(f"{voice.name}|{text}".encode()))
            return self._synthesize_here(text, voice)

        return call_in_fresh_fork(in_child, f"espeak-ng crashed synthesizing {text!r} with {voice.name}")

    def _synthesize_here(self, text: str, voice: Voice) -> Speech:
        if self.lib.espeak_SetVoiceByName(voice.name.encode()) != 0:
            raise EngineUnavailable(f"espeak-ng has no voice {voice.name!r} (package espeak-ng-data)")
        self.lib.espeak_SetParameter(PARAM_RATE, int(voice.param("rate", 165)), 0)
        self.lib.espeak_SetParameter(PARAM_PITCH, int(voice.param("pitch", 50)), 0)
        self.lib.espeak_SetParameter(PARAM_RANGE, int(voice.param("range", 50)), 0)
        self._chunks, self._events = [], []
        data = text.encode("utf-8")
        if self.lib.espeak_Synth(data, len(data) + 1, 0, POS_CHARACTER, 0, CHARS_UTF8, None, None) != 0:
            raise SynthesisError(f"espeak-ng failed to synthesize {text!r} with {voice.name}")
        self.lib.espeak_Synchronize()
        if not self._chunks:
            raise SynthesisError(f"espeak-ng produced no audio for {text!r} with {voice.name}")
        pcm = np.concatenate(self._chunks)
        audio = pcm16_to_float(pcm)
        phones = phones_from_events(self._events, len(audio), self.sample_rate)
        # espeak places a stop at its release; the closure before it belongs to the stop.
        phones = move_stop_onsets(phones, audio, self.sample_rate)
        return Speech(audio, self.sample_rate, phones, voice, text).check()
