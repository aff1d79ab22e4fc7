"""Hostile pickles, written opcode by opcode here: the restricted unpickler refuses every
allocation larger than the pickle could legitimately rebuild before making it (memory stays
flat), and still reads real templates.pkl files of every protocol."""
import pickle
import resource
import struct
import tracemalloc

import numpy as np
import pytest

from facepolicy.datasets import restricted_pickle
from facepolicy.datasets.restricted_pickle import RefusedPickle, load_pickle

GB3 = 3_000_000_000


def long1(n: int) -> bytes:
    raw = n.to_bytes((n.bit_length() + 8) // 8, "little", signed=True)
    return pickle.LONG1 + bytes([len(raw)]) + raw


def glob(module: str, name: str) -> bytes:
    return pickle.GLOBAL + f"{module}\n{name}\n".encode()


def short_bytes(b: bytes) -> bytes:
    return pickle.SHORT_BINBYTES + bytes([len(b)]) + b


def short_str(s: str) -> bytes:
    b = s.encode()
    return pickle.SHORT_BINUNICODE + bytes([len(b)]) + b


P = b"\x80\x03"  # protocol 3 header


def dtype(code: str) -> bytes:
    return glob("numpy", "dtype") + short_str(code) + pickle.NEWFALSE + pickle.NEWTRUE + pickle.TUPLE3 + pickle.REDUCE


def reconstruct(shape: bytes, dt: bytes) -> bytes:
    return (glob("numpy.core.multiarray", "_reconstruct") + glob("numpy", "ndarray") + shape + dt
            + pickle.TUPLE3 + pickle.REDUCE)


HOSTILE = {
    "bytearray(3e9)": (P + glob("builtins", "bytearray") + long1(GB3) + pickle.TUPLE1 + pickle.REDUCE + pickle.STOP,
                       r"refusing to allocate 2\.8 GiB for bytearray\(3000000000\)"),
    "_reconstruct shape (3e9,)": (P + reconstruct(long1(GB3) + pickle.TUPLE1, short_bytes(b"b")) + pickle.STOP,
                                  r"refusing to allocate 2\.8 GiB for a numpy array of shape \(3000000000,\)"),
    "_reconstruct float64 (1e5, 1e5)": (
        P + reconstruct(long1(100_000) + long1(100_000) + pickle.TUPLE2, short_bytes(b"d")) + pickle.STOP,
        r"refusing to allocate 74\.5 GiB for a numpy array of shape \(100000, 100000\)"),
    "ndarray((1e5, 1e5))": (P + glob("numpy", "ndarray") + long1(100_000) + long1(100_000) + pickle.TUPLE2
                            + pickle.TUPLE1 + pickle.REDUCE + pickle.STOP, r"refusing to allocate 74\.5 GiB"),
    "ndarray.__new__ (NEWOBJ)": (b"\x80\x04" + glob("numpy", "ndarray") + long1(GB3) + pickle.TUPLE1 + pickle.TUPLE1
                                 + pickle.NEWOBJ + pickle.STOP, r"refusing to allocate 22\.4 GiB for a numpy array"),
    "object array state (1e9,)": (
        P + reconstruct(pickle.BININT1 + b"\x00" + pickle.TUPLE1, short_bytes(b"b"))
        + pickle.MARK + pickle.BININT1 + b"\x01" + long1(10**9) + pickle.TUPLE1 + dtype("O8") + pickle.NEWFALSE
        + pickle.EMPTY_LIST + pickle.TUPLE + pickle.BUILD + pickle.STOP,
        r"refusing an object array of shape \(1000000000,\): its data holds 0 items"),
    "float array state (1e9,) with 8 bytes": (
        P + reconstruct(pickle.BININT1 + b"\x00" + pickle.TUPLE1, short_bytes(b"b"))
        + pickle.MARK + pickle.BININT1 + b"\x01" + long1(10**9) + pickle.TUPLE1 + dtype("f8") + pickle.NEWFALSE
        + short_bytes(b"\0" * 8) + pickle.TUPLE + pickle.BUILD + pickle.STOP,
        r"refusing a numpy array of shape \(1000000000,\) \(7\.5 GiB\): its data holds 8 bytes"),
    "void scalar of 1.9 GiB": (P + glob("numpy.core.multiarray", "scalar") + dtype("V2000000000") + short_bytes(b"")
                               + pickle.TUPLE2 + pickle.REDUCE + pickle.STOP, r"refusing to allocate 1\.9 GiB for a numpy scalar"),
    "nested _codecs.encode(hex)": (
        P + glob("_codecs", "encode") * 2 + short_str("x") + short_str("hex") + pickle.TUPLE2 + pickle.REDUCE
        + short_str("hex") + pickle.TUPLE2 + pickle.REDUCE + pickle.STOP,
        r"refusing _codecs\.encode\(\.\.\., 'hex'\)"),
    "string multiplication": (P + glob("operator", "mul") + short_str("x") + long1(GB3) + pickle.TUPLE2 + pickle.REDUCE
                              + pickle.STOP, r"refusing to load global operator\.mul"),
    "str.__mul__ by STACK_GLOBAL": (b"\x80\x04" + short_str("builtins") + short_str("str.__mul__") + pickle.STACK_GLOBAL
                                    + pickle.STOP, r"refusing to load global builtins\.str\.__mul__"),
    "list(bytearray(1e9))": (P + glob("builtins", "list") + glob("builtins", "bytearray") + long1(10**9) + pickle.TUPLE1
                             + pickle.REDUCE + pickle.TUPLE1 + pickle.REDUCE + pickle.STOP,
                             r"refusing to allocate 953\.7 MiB for bytearray\(1000000000\)"),
}


@pytest.mark.parametrize("name", list(HOSTILE))
def test_a_hostile_pickle_is_refused_before_it_allocates(tmp_path, name):
    data, pattern = HOSTILE[name]
    assert len(data) < 200
    path = tmp_path / "templates.pkl"
    path.write_bytes(data)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    tracemalloc.start()
    try:
        with pytest.raises(RefusedPickle, match=pattern) as info:
            load_pickle(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(path) in str(info.value)
    assert peak < 16 << 20, f"{peak} bytes allocated"
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss < 200 << 10  # < 200 MiB more resident


def test_the_refusal_says_what_to_do(tmp_path):
    path = tmp_path / "templates.pkl"
    path.write_bytes(HOSTILE["bytearray(3e9)"][0])
    with pytest.raises(RefusedPickle) as info:
        load_pickle(path)
    msg = str(info.value)
    assert f"this {path.stat().st_size}-byte pickle may rebuild at most" in msg and "get a fresh copy of the dataset" in msg


def test_a_length_field_past_the_end_is_a_clear_error(tmp_path):
    path = tmp_path / "templates.pkl"
    path.write_bytes(b"\x80\x04" + pickle.BINBYTES8 + struct.pack("<Q", GB3) + b"abc")
    tracemalloc.start()
    try:
        with pytest.raises(pickle.UnpicklingError, match=r"templates\.pkl: not a readable pickle"):
            load_pickle(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 << 20


def test_a_file_larger_than_any_templates_pkl_is_refused_unread(tmp_path, monkeypatch):
    path = tmp_path / "templates.pkl"
    path.write_bytes(pickle.dumps(list(range(1000))))
    monkeypatch.setattr(restricted_pickle, "MAX_FILE_BYTES", 100)
    with pytest.raises(RefusedPickle, match=r"templates\.pkl: .* larger than any templates\.pkl"):
        load_pickle(path)


@pytest.mark.parametrize("protocol", [0, 1, 2, 3, 4, 5])
def test_real_templates_of_every_protocol_still_load(tmp_path, protocol):
    rng = np.random.default_rng(0)
    templates = {f"subject{i}": rng.normal(size=(5023, 3)) for i in range(12)}
    templates["meta"] = {"ids": np.arange(10), "names": np.array(["a", "b"], dtype=object),
                         "scale": np.float32(0.5), "raw": bytearray(b"xyz"), "set": {1, 2}, "t": (1, 2.0, "s")}
    path = tmp_path / "templates.pkl"
    path.write_bytes(pickle.dumps(templates, protocol=protocol))
    out = load_pickle(path)
    for k in (f"subject{i}" for i in range(12)):
        np.testing.assert_array_equal(out[k], templates[k])
    meta = out["meta"]
    assert list(meta["names"]) == ["a", "b"] and meta["raw"] == bytearray(b"xyz") and meta["set"] == {1, 2}
    assert meta["scale"] == np.float32(0.5) and meta["t"] == (1, 2.0, "s")
    np.testing.assert_array_equal(meta["ids"], np.arange(10))
