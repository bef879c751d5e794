"""A run's fingerprint: a hash of everything a traced step depends on, computed without tracing.

Tracing the step (:class:`~neuroadapt.sim.engine.CompiledChunk`) takes seconds; a cached package is
found by the hash of the traced graph, so a warm run used to pay the trace only to learn the key of
a package it already had.  :func:`fingerprint` hashes what the trace reads instead — the closed
loop's blocks (classes, every attribute, tensors by value), the run plan, the carry's shapes, and the
source of every module that defines a class or function met on the way (and of the engine, and what
those modules' globals name) together with the public plain-data globals of the modules outside the
installed libraries — and an index in the cache maps that hash to the traced
graph's key and its lifted constants.  Equal fingerprints mean equal inputs to the same code, hence
the same traced graph.

Anything the walk cannot see into (an object of C code, an open file, a generator ...) makes the
fingerprint ``None``: such a run is traced as before.
"""
from __future__ import annotations

import enum
import hashlib
import inspect
import os
import sys
import types
from typing import Any, Dict, Optional, Set

import numpy as np
import torch

__all__ = ["fingerprint", "Unfingerprintable"]

_SIMPLE = (type(None), bool, int, float, complex, str, bytes)
#: objects met by the walk whose value is their identity and which carry no run state
_OPAQUE_TYPES = (torch.dtype, torch.device, torch.layout, torch.memory_format)


class Unfingerprintable(TypeError):
    """An object the fingerprint walk cannot see into."""


class _Walk:
    def __init__(self):
        self.h = hashlib.sha256()
        self.memo: Dict[int, int] = {}
        self.keep: list = []  # keeps walked objects alive, so that their ids stay unique
        self.modules: Set[str] = set()

    def put(self, *parts: Any) -> None:
        for p in parts:
            self.h.update(p if isinstance(p, bytes) else str(p).encode())
            self.h.update(b"\x1f")

    def module_of(self, obj) -> None:
        name = getattr(obj, "__module__", None)
        if isinstance(name, str) and name in sys.modules:
            self.modules.add(name)

    def walk(self, x: Any, depth: int = 0) -> None:
        if depth > 200:
            raise Unfingerprintable("nesting deeper than 200")
        t = type(x)
        if t in _SIMPLE:
            self.put(t.__name__, repr(x))
            return
        if isinstance(x, _OPAQUE_TYPES):
            self.put(t.__name__, repr(x))
            return
        i = id(x)
        if i in self.memo:
            self.put("ref", self.memo[i])
            return
        self.memo[i] = len(self.memo)
        self.keep.append(x)
        if isinstance(x, torch.Tensor):
            v = x.detach()
            if v.is_sparse or v.is_quantized or v.device.type == "meta":
                raise Unfingerprintable(f"tensor of layout {v.layout}")
            self.put("T", v.dtype, tuple(v.shape), v.device, v.requires_grad)
            v = v.cpu().resolve_conj().resolve_neg()
            if v.dtype in (torch.bfloat16, torch.float16):
                v = v.float()  # exact
            self.put(np.ascontiguousarray(v.numpy()).tobytes())
            return
        if isinstance(x, np.ndarray):
            if x.dtype == object:
                self.put("A", x.shape)
                for e in x.reshape(-1):
                    self.walk(e, depth + 1)
                return
            self.put("A", x.dtype.str, x.shape, np.ascontiguousarray(x).tobytes())
            return
        if isinstance(x, np.generic):
            self.put("np", x.dtype.str, x.tobytes())
            return
        if isinstance(x, enum.Enum):
            self.put("E", t.__module__, t.__qualname__, x.name)
            self.module_of(t)
            return
        if isinstance(x, (list, tuple, set, frozenset)):
            items = sorted(x, key=repr) if isinstance(x, (set, frozenset)) else x
            self.put(t.__name__, len(items))
            for e in items:
                self.walk(e, depth + 1)
            return
        if isinstance(x, dict):
            self.put(t.__name__, len(x))
            for k, v in x.items():
                self.walk(k, depth + 1)
                self.walk(v, depth + 1)
            return
        if isinstance(x, type):
            self.put("cls", x.__module__, x.__qualname__)
            self.module_of(x)
            return
        if isinstance(x, types.FunctionType):
            self.put("fn", x.__module__, x.__qualname__)
            self.module_of(x)
            self.code(x.__code__, depth)
            self.walk(x.__defaults__, depth + 1)
            self.walk(x.__kwdefaults__, depth + 1)
            for cell in x.__closure__ or ():
                self.walk(cell.cell_contents, depth + 1)
            return
        if isinstance(x, types.MethodType):
            self.put("method")
            self.walk(x.__func__, depth + 1)
            self.walk(x.__self__, depth + 1)
            return
        if isinstance(x, types.ModuleType):
            self.put("module", x.__name__)
            self.modules.add(x.__name__)
            return
        if isinstance(x, (types.BuiltinFunctionType, types.BuiltinMethodType)):
            self.put("builtin", getattr(x, "__module__", None), x.__qualname__)
            return
        if hasattr(x, "__dict__") or hasattr(t, "__slots__"):
            if t.__module__ in ("builtins",) or not _python_class(t):
                raise Unfingerprintable(f"object of {t.__module__}.{t.__qualname__}")
            self.put("obj", t.__module__, t.__qualname__)
            for klass in t.__mro__:
                self.module_of(klass)
            for klass in t.__mro__:
                slots = klass.__dict__.get("__slots__", ())
                for s in (slots,) if isinstance(slots, str) else slots:
                    if s in ("__dict__", "__weakref__"):
                        continue
                    self.put("slot", s)
                    self.walk(getattr(x, s, _MISSING), depth + 1)
            d = getattr(x, "__dict__", None)
            if d is not None:
                self.walk(dict(d), depth + 1)
            return
        if x is _MISSING:
            self.put("missing")
            return
        raise Unfingerprintable(f"object of {t.__module__}.{t.__qualname__}")

    def code(self, co: types.CodeType, depth: int) -> None:
        self.put("code", co.co_code, co.co_names, co.co_varnames, co.co_freevars)
        for c in co.co_consts:
            if isinstance(c, types.CodeType):
                self.code(c, depth + 1)
            else:
                self.walk(c, depth + 1)


class _Missing:
    def __repr__(self):
        return "<missing>"


_MISSING = _Missing()


def _python_class(t: type) -> bool:
    """A class written in Python, whose instances keep their state in ``__dict__`` / slots: every
    class of its MRO but ``object`` is a heap type of a module with Python source."""
    for k in t.__mro__:
        if k is object:
            continue
        if not (k.__flags__ & _HEAPTYPE):
            return False
        f = getattr(sys.modules.get(k.__module__), "__file__", None) or ""
        if not f.endswith(".py"):
            return False
    return True


_HEAPTYPE = 1 << 9


def _plain(v: Any, depth: int = 0) -> bool:
    """Plain data: numbers, strings, and tuples / lists / dicts of plain data (a module's settings)."""
    if depth > 4:
        return False
    if type(v) in _SIMPLE:
        return True
    if isinstance(v, (tuple, list, frozenset)):
        return all(_plain(e, depth + 1) for e in v)
    if isinstance(v, dict):
        return all(_plain(k, depth + 1) and _plain(e, depth + 1) for k, e in v.items())
    return False


def _stable_repr(v: Any) -> str:
    """``repr`` of plain data with its frozensets' elements sorted: a set's order follows the string
    hashes, which differ from process to process."""
    if isinstance(v, frozenset):
        return "frozenset({" + ", ".join(sorted(_stable_repr(e) for e in v)) + "})"
    if isinstance(v, list):
        return "[" + ", ".join(_stable_repr(e) for e in v) + "]"
    if isinstance(v, tuple):
        inner = ", ".join(_stable_repr(e) for e in v)
        return f"({inner},)" if len(v) == 1 else f"({inner})"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_stable_repr(k)}: {_stable_repr(e)}" for k, e in v.items()) + "}"
    return repr(v)


_SOURCE_CACHE: Dict[str, bytes] = {}


def _source_digest(name: str) -> bytes:
    mod = sys.modules.get(name)
    path = getattr(mod, "__file__", None)
    if not path or not path.endswith(".py"):
        if name == "__main__" or not (name in sys.builtin_module_names or path):
            # an interactive session's code: nothing to hash it by
            raise Unfingerprintable(f"module {name} has no Python source")
        return b"compiled module"  # built into the interpreter or an extension: versioned with it
    st = os.stat(path)
    key = f"{path}:{st.st_mtime_ns}:{st.st_size}"
    if key not in _SOURCE_CACHE:
        with open(path, "rb") as fh:
            _SOURCE_CACHE[key] = hashlib.sha256(fh.read()).digest()
    return _SOURCE_CACHE[key]


def _library_dirs() -> tuple:
    import sysconfig

    dirs = {sysconfig.get_paths().get(k) for k in ("stdlib", "platstdlib", "purelib", "platlib")}
    return tuple(os.path.abspath(d) + os.sep for d in dirs if d)


#: neuroadapt's entry points: loaded or not depending on how the process was started (``neuroadapt run``
#: imports ``neuroadapt.cli``, ``python -m neuroadapt.cli`` runs it as ``__main__``), and no step runs them
ENTRY_POINTS = frozenset({"neuroadapt.cli", "neuroadapt.__main__"})


def _closure(names: Set[str]) -> Set[str]:
    """``names`` and, for every module outside the installed libraries (the user's and neuroadapt's
    code), the modules of the functions, classes and modules its globals name, transitively: a block
    method calling a helper imported from another file depends on that file too.  Installed
    libraries count by their own source only (torch's version is part of the fingerprint)."""
    libs = _library_dirs()
    out: Set[str] = set()
    todo = [n for n in names if n in sys.modules]
    while todo:
        name = todo.pop()
        if name in out:
            continue
        out.add(name)
        mod = sys.modules.get(name)
        path = os.path.abspath(getattr(mod, "__file__", None) or "")
        if not path or path.startswith(libs):
            continue
        for v in list(vars(mod).values()):
            if isinstance(v, types.ModuleType):
                m = v.__name__
            elif isinstance(v, (types.FunctionType, type)):
                m = getattr(v, "__module__", None)
            else:
                continue
            if isinstance(m, str) and m in sys.modules and m not in out and m not in ENTRY_POINTS:
                todo.append(m)
    return out


def fingerprint(*objects: Any) -> Optional[str]:
    """The hash of ``objects`` and of the code they run (module docstring), or ``None`` when an
    object cannot be walked.

    Every ``neuroadapt`` module loaded is part of the code, but the command-line entry points
    (:data:`ENTRY_POINTS`: whether they are loaded depends on how the process was started); so is
    every module defining a class or function met in the walk, with its plain-data module globals
    (settings changed at run time count).  Torch's version and default dtype are included.

    Examples
    --------
    >>> import torch
    >>> a = fingerprint({"gain": torch.tensor([1.0, 2.0])})
    >>> a == fingerprint({"gain": torch.tensor([1.0, 2.0])}), a == fingerprint({"gain": torch.tensor([1.0, 3.0])})
    (True, False)
    """
    w = _Walk()
    try:
        w.put(torch.__version__, torch.get_default_dtype())
        for o in objects:
            w.walk(o)
        libs = _library_dirs()
        mods = _closure({n for n in list(sys.modules) if (n == "neuroadapt" or n.startswith("neuroadapt."))
                         and n not in ENTRY_POINTS} | w.modules)
        for name in sorted(mods):
            mod = sys.modules.get(name)
            if mod is None:
                continue
            w.put("src", name, _source_digest(name))
            path = os.path.abspath(getattr(mod, "__file__", None) or "")
            if not path or path.startswith(libs):
                continue  # an installed library: its source (and torch's version) stand for it
            for k, v in sorted(vars(mod).items()):
                # settings: public scalars, and containers of plain data under UPPER_CASE names
                # (private globals are caches and per-process state)
                if not k.startswith("_") and (type(v) in _SIMPLE or (k.isupper() and _plain(v))):
                    w.put("g", k, _stable_repr(v))
    except (Unfingerprintable, RecursionError):
        return None
    return w.h.hexdigest()[:32]
