"""Load `templates.pkl` without letting a pickle run code or exhaust memory: only numpy arrays,
numpy scalars and dtypes, and plain containers may be rebuilt; any other global is refused before
it is called, and every allocation an allowed constructor would make (an array's shape × itemsize,
a bytearray's size, a container built from another object) is checked against a budget derived
from the pickle's own length before it is made. A legitimate pickle carries its data, so what it
rebuilds is about as large as the file; a 48-byte file asking for 3 GB is refused."""
from __future__ import annotations

import io
import math
import pickle
from pathlib import Path

# (module, name) pairs a numpy-array pickle needs, under numpy 1 and numpy 2 module names.
_ALLOWED = {
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
    ("collections", "OrderedDict"),
    ("_codecs", "encode"),  # protocol-2 pickles written by Python 3 rebuild bytes with it
    ("builtins", "dict"), ("builtins", "list"), ("builtins", "tuple"), ("builtins", "set"),
    ("builtins", "frozenset"), ("builtins", "bytearray"), ("__builtin__", "set"), ("__builtin__", "frozenset"),
    ("__builtin__", "bytearray"),
}

MAX_FILE_BYTES = 2 << 30  # no templates.pkl is near this; refused before a byte is read
MAX_REBUILT_BYTES = 2 << 30  # the most all allocations of one pickle may add up to
EXPANSION = 16  # a pickle may rebuild up to EXPANSION × its own length (+ SLACK)
SLACK = 16 << 20
# The codecs protocol-2 pickles use to rebuild bytes from text: output length = input length.
_BYTE_CODECS = {"latin1", "latin-1", "latin_1", "iso-8859-1", "iso8859-1", "l1"}


class RefusedPickle(pickle.UnpicklingError):
    pass


def _import(module: str, name: str):
    import importlib

    if module == "__builtin__":
        module = "builtins"  # Python 2's name, in protocol 0-2 pickles
    if module.startswith("numpy.core"):
        module = "numpy._core" + module[len("numpy.core"):]  # numpy 2 renamed the package
    try:
        return getattr(importlib.import_module(module), name)
    except ModuleNotFoundError:
        return getattr(importlib.import_module(module.replace("numpy._core", "numpy.core")), name)


class _RestrictedUnpickler(pickle._Unpickler):
    """The pure-Python unpickler, so that every call a pickle makes (REDUCE, NEWOBJ, INST/OBJ) and
    every BUILD passes a check first; the C unpickler offers no hook between opcode and call."""

    dispatch = dict(pickle._Unpickler.dispatch)

    def __init__(self, data: bytes, source: str):
        super().__init__(io.BytesIO(data), encoding="latin1")  # VOCASET's templates.pkl was written by Python 2
        self.source = source
        self.size = len(data)
        self.budget = min(MAX_REBUILT_BYTES, EXPANSION * len(data) + SLACK)
        self.spent = 0
        import numpy as np

        self.np = np
        self.checks = {
            np.ndarray: self._check_ndarray, np.dtype: None, bytearray: self._check_bytearray,
            _import("numpy._core.multiarray", "_reconstruct"): self._check_reconstruct,
            _import("numpy._core.multiarray", "scalar"): self._check_scalar,
            _import("numpy._core.numeric", "_frombuffer"): self._check_frombuffer,
            _import("_codecs", "encode"): self._check_encode,
        }
        for container in (dict, list, tuple, set, frozenset, _import("collections", "OrderedDict")):
            self.checks[container] = self._check_container

    # -- the budget ------------------------------------------------------------------------
    def _spend(self, nbytes: int, what: str) -> None:
        if nbytes < 0:
            raise RefusedPickle(f"{self.source}: refusing {what}: a negative size")
        if self.spent + nbytes > self.budget:
            raise RefusedPickle(
                f"{self.source}: refusing to allocate {_human(nbytes)} for {what}: this {self.size}-byte pickle may "
                f"rebuild at most {_human(self.budget)} in all ({EXPANSION}× its length + {_human(SLACK)}, at most "
                f"{_human(MAX_REBUILT_BYTES)}); a real templates.pkl carries its data, so this file is damaged or "
                "hostile: get a fresh copy of the dataset")
        self.spent += nbytes

    def _shape_bytes(self, shape, dtype, what: str) -> int:
        np = self.np
        if isinstance(shape, (int, np.integer)):
            shape = (shape,)
        if not isinstance(shape, (tuple, list)) or not all(isinstance(n, (int, np.integer)) for n in shape):
            raise RefusedPickle(f"{self.source}: refusing {what}: shape {shape!r} is not a tuple of integers")
        if any(n < 0 for n in shape):
            raise RefusedPickle(f"{self.source}: refusing {what}: negative dimension in shape {tuple(shape)}")
        try:
            itemsize = np.dtype(dtype).itemsize
        except Exception as exc:  # noqa: BLE001 - any bad dtype is the pickle's defect
            raise RefusedPickle(f"{self.source}: refusing {what}: {dtype!r} is not a dtype ({exc})") from exc
        return math.prod(int(n) for n in shape) * max(itemsize, 1)

    # -- one check per allowed callable; args as the pickle passes them --------------------
    def _check_ndarray(self, args, kwargs):
        shape = args[0] if args else kwargs.get("shape", ())
        dtype = args[1] if len(args) > 1 else kwargs.get("dtype", float)
        buffer = args[2] if len(args) > 2 else kwargs.get("buffer")
        nbytes = self._shape_bytes(shape, dtype, "a numpy array")
        if buffer is None:
            self._spend(nbytes, f"a numpy array of shape {shape!r}")

    def _check_reconstruct(self, args, kwargs):
        if len(args) >= 3:
            self._spend(self._shape_bytes(args[1], args[2], "a numpy array"), f"a numpy array of shape {args[1]!r}")

    def _check_scalar(self, args, kwargs):
        if args:
            self._spend(self._shape_bytes((), args[0], "a numpy scalar"), f"a numpy scalar of {args[0]!r}")

    def _check_frombuffer(self, args, kwargs):
        if len(args) >= 3:
            nbytes = self._shape_bytes(args[2], args[1], "a numpy array from a buffer")
            have = len(memoryview(args[0]).cast("B")) if isinstance(args[0], (bytes, bytearray, memoryview)) else 0
            if nbytes > have:
                raise RefusedPickle(f"{self.source}: refusing a numpy array of shape {args[2]!r}: it needs {_human(nbytes)} "
                                    f"but its buffer holds {_human(have)}")

    def _check_bytearray(self, args, kwargs):
        source = args[0] if args else kwargs.get("source", b"")
        if isinstance(source, (int, self.np.integer)) and not isinstance(source, bool):
            self._spend(int(source), f"bytearray({int(source)})")
        elif hasattr(source, "__len__"):
            self._spend(len(source), "a bytearray")
        elif source is not None:
            raise RefusedPickle(f"{self.source}: refusing bytearray({type(source).__name__}): only sizes, bytes, "
                                "text and lists rebuild a bytearray here")

    def _check_encode(self, args, kwargs):
        encoding = args[1] if len(args) > 1 else kwargs.get("encoding", "utf-8")
        if not isinstance(encoding, str) or encoding.lower() not in _BYTE_CODECS:
            raise RefusedPickle(f"{self.source}: refusing _codecs.encode(..., {encoding!r}): only latin-1, the codec "
                                "pickles use to rebuild bytes, is allowed")
        if args and hasattr(args[0], "__len__"):
            self._spend(len(args[0]), "bytes rebuilt from text")

    def _check_container(self, args, kwargs):
        for a in list(args) + list(kwargs.values()):
            if hasattr(a, "__len__"):
                self._spend(8 * len(a), f"a container of {len(a)} items")
            elif a is not None:
                raise RefusedPickle(f"{self.source}: refusing to build a container from a {type(a).__name__}")

    def _checked_call(self, func, args, kwargs=None, new: bool = False):
        kwargs = kwargs or {}
        if func not in self.checks:
            raise RefusedPickle(f"{self.source}: refusing to call {getattr(func, '__name__', func)!r}: only numpy arrays "
                                "and plain containers may be rebuilt")
        if not isinstance(args, tuple):
            raise RefusedPickle(f"{self.source}: refusing a call whose arguments are a {type(args).__name__}")
        check = self.checks[func]
        if check is not None:
            check(args, kwargs)
        return func.__new__(func, *args, **kwargs) if new else func(*args, **kwargs)

    # -- the opcodes that call or build -----------------------------------------------------
    def find_class(self, module: str, name: str):
        if (module, name) not in _ALLOWED:
            raise RefusedPickle(f"{self.source}: refusing to load global {module}.{name}: this file may only "
                                "contain numpy arrays and plain containers (is it really a templates.pkl?)")
        return _import(module, name)

    def load_reduce(self):
        args = self.stack.pop()
        self.stack[-1] = self._checked_call(self.stack[-1], args)
    dispatch[pickle.REDUCE[0]] = load_reduce

    def load_newobj(self):
        args = self.stack.pop()
        cls = self.stack.pop()
        self.append(self._checked_call(cls, args, new=True))
    dispatch[pickle.NEWOBJ[0]] = load_newobj

    def load_newobj_ex(self):
        kwargs = self.stack.pop()
        args = self.stack.pop()
        cls = self.stack.pop()
        if not isinstance(kwargs, dict):
            raise RefusedPickle(f"{self.source}: refusing NEWOBJ_EX with {type(kwargs).__name__} keywords")
        self.append(self._checked_call(cls, args, kwargs, new=True))
    dispatch[pickle.NEWOBJ_EX[0]] = load_newobj_ex

    def _instantiate(self, klass, args):  # INST and OBJ (protocols 0 and 1)
        self.append(self._checked_call(klass, tuple(args)))

    def load_build(self):
        state, inst = self.stack[-1], self.stack[-2]
        if isinstance(inst, self.np.ndarray):
            self._check_array_state(state)
        elif not isinstance(inst, (self.np.dtype, _import("collections", "OrderedDict"))):
            raise RefusedPickle(f"{self.source}: refusing to set the state of a {type(inst).__name__}")
        super().load_build()
    dispatch[pickle.BUILD[0]] = load_build

    def _check_array_state(self, state):
        """ndarray.__setstate__((version,) shape, dtype, is_fortran, data) allocates shape × itemsize
        before it reads the data of an object array: check the size and that the data is that big."""
        if not isinstance(state, tuple) or len(state) not in (4, 5):
            raise RefusedPickle(f"{self.source}: refusing a numpy array state that is not a 4- or 5-tuple")
        shape, dtype, _, data = state[-4:]
        nbytes = self._shape_bytes(shape, dtype, "a numpy array's state")
        n = math.prod(int(x) for x in shape)
        if isinstance(dtype, self.np.dtype) and dtype.hasobject:
            if not isinstance(data, list) or len(data) != n:
                raise RefusedPickle(f"{self.source}: refusing an object array of shape {tuple(shape)}: its data holds "
                                    f"{len(data) if hasattr(data, '__len__') else 'no'} items")
        elif not hasattr(data, "__len__") or len(data) != nbytes:
            raise RefusedPickle(f"{self.source}: refusing a numpy array of shape {tuple(shape)} ({_human(nbytes)}): "
                                f"its data holds {_human(len(data)) if hasattr(data, '__len__') else 'nothing'}")
        self._spend(nbytes, f"a numpy array of shape {tuple(shape)}")


def _human(n: int) -> str:
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n} bytes"


def load_pickle(path: str | Path):
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise pickle.UnpicklingError(f"{path}: cannot be read ({exc.strerror})") from exc
    if size > MAX_FILE_BYTES:
        raise RefusedPickle(f"{path}: {_human(size)}, larger than any templates.pkl ({_human(MAX_FILE_BYTES)} at most): "
                            "is it really a templates.pkl?")
    data = path.read_bytes()  # read whole: a length field in the pickle cannot make a read allocate more
    try:
        return _RestrictedUnpickler(data, str(path)).load()
    except RefusedPickle:
        raise
    except RecursionError as exc:
        raise RefusedPickle(f"{path}: nested too deeply to be a templates.pkl") from exc
    except Exception as exc:
        raise pickle.UnpicklingError(f"{path}: not a readable pickle ({type(exc).__name__}: {exc})") from exc
