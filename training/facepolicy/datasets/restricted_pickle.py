"""Load `templates.pkl` without letting a pickle run code: only numpy arrays, numpy scalars and
dtypes, and plain containers may be rebuilt; any other global is refused before it is called."""
from __future__ import annotations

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
}


class RefusedPickle(pickle.UnpicklingError):
    pass


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, file, source: str):
        super().__init__(file, encoding="latin1")  # VOCASET's templates.pkl was written by Python 2
        self.source = source

    def find_class(self, module: str, name: str):
        if (module, name) not in _ALLOWED:
            raise RefusedPickle(f"{self.source}: refusing to load global {module}.{name}: this file may only "
                                "contain numpy arrays and plain containers (is it really a templates.pkl?)")
        if module.startswith("numpy.core"):
            module = "numpy._core" + module[len("numpy.core"):]  # numpy 2 renamed the package
        import importlib

        try:
            return getattr(importlib.import_module(module), name)
        except ModuleNotFoundError:
            return getattr(importlib.import_module(module.replace("numpy._core", "numpy.core")), name)


def load_pickle(path: str | Path):
    path = Path(path)
    with open(path, "rb") as f:
        try:
            return _RestrictedUnpickler(f, str(path)).load()
        except RefusedPickle:
            raise
        except Exception as exc:
            raise pickle.UnpicklingError(f"{path}: not a readable pickle ({type(exc).__name__}: {exc})") from exc
