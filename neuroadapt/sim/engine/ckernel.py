"""The C kernel: the traced step written out as plain C, built with the system C compiler in seconds.

AOTInductor's package (:mod:`~neuroadapt.sim.engine.compiled`) is the fastest engine for large batches,
but building it takes 25–60 s per shape — longer than most single runs.  The C kernel is the same
traced step (:meth:`~neuroadapt.sim.engine.CompiledChunk.trace`: an aten-level FX graph on static
shapes) translated node by node into loops over the node's own shape and strides:

* a view (``view``, ``slice``, ``select``, ``permute``, ``expand``, …) is no code: it reads its base's
  storage at the offset and strides the trace recorded;
* an elementwise op is one loop nest over its output (inputs broadcast by zero strides);
* a reduction (``sum``, ``amax``, ``any``, ``all``, ``linalg_vector_norm``, ``argmax``, ``min``/``max``
  with indices) is a loop nest over the kept dimensions around one over the reduced ones, in index order;
* ``cat``, ``stack``, ``index``, ``gather`` are copies with computed offsets, ``copy_`` into a buffer of
  the step's own (``dx[:, j] = v``) a copy in place;
* the eigenvalues of ``torch.linalg.eigvalsh`` (``_linalg_eigh`` whose eigenvectors no node reads) are
  LAPACK's ``dsyevd``/``ssyevd`` from torch's own CPU library, called per matrix as torch calls it
  (``jobz = 'N'``, a column-major copy, the workspace torch's query gives): the eager engine's bits;
  ``torch.linalg.solve`` likewise ``?getrf`` + ``?getrs`` on column-major copies, ``torch.linalg.det``
  ``?getrf`` and the pivots' sign times the diagonal's product.

The chunk's ``while`` loop is a C ``for`` over the steps (:func:`generate`), the buffers of one step
live in a workspace planned once (a buffer is reused after its last reader), a carried pool whose new
value reads nothing of its old one but each entry's own place is written in place at the end of the
step (a record slot only where the step records into it), and the source is
compiled with ``cc -Og`` (up to 8 members) or ``-O1``, ``-ffp-contract=off`` (no fast-math, no
contraction: every operation rounds as the eager engine's does; libm's ``exp``/``sin`` may differ from
torch's in the last bit).  An op outside
:data:`SUPPORTED` raises :class:`UnsupportedOp` naming it, and the caller keeps its other engines.

Built libraries are cached beside the AOTInductor packages (``ckernel-<hash>.so`` in
:func:`~neuroadapt.sim.engine.cache_dir`).
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import math
import operator
import os
import shutil
import subprocess
import tempfile
import time as _time
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import torch

from .tracer import where_text

Tensor = torch.Tensor
_aten = torch.ops.aten

#: Bump when the generated code's convention changes (part of the library's hash).
CKERNEL_VERSION = "1"
#: Flags of the build: optimised, strict IEEE arithmetic (no contraction into FMAs, no fast-math).
#: Node blocks per generated function (see :func:`generate`).
PART_BLOCKS = 32
CFLAGS = ("-std=c99", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-fno-math-errno")
#: Optimisation of a kernel of up to :data:`SMALL_MEMBERS` members, and of a larger one.  Measured on the
#: wing-rock case (2-core machine, gcc 12): one member, -Og builds in 0.33 s and runs 10.0 us per step,
#: -O1 0.88 s / 8.0 us, -O2 1.16 s / 9.4 us; 64 members, -Og 0.59 s / 785 us, -O1 2.06 s / 452 us,
#: -O2 2.05 s / 460 us.  A small kernel's build is most of its run; a large one's steps are.
OPT_SMALL, OPT_LARGE, SMALL_MEMBERS = "-Og", "-O1", 8

_CTYPES = {torch.float64: "double", torch.float32: "float", torch.int64: "int64_t", torch.int32: "int32_t",
           torch.int16: "int16_t", torch.int8: "int8_t", torch.uint8: "uint8_t", torch.bool: "uint8_t"}
_SHORT = {torch.float64: "f64", torch.float32: "f32", torch.int64: "i64", torch.int32: "i32", torch.int16: "i16",
          torch.int8: "i8", torch.uint8: "u8", torch.bool: "b8"}


class UnsupportedOp(RuntimeError):
    """The traced step holds an operation the C kernel does not translate (its message names it)."""


def compiler() -> Optional[str]:
    """The C compiler used (``$CC``, else ``cc``, ``gcc`` or ``clang`` on the ``PATH``), or ``None``."""
    cc = os.environ.get("CC")
    if cc and shutil.which(cc.split()[0]):
        return cc
    for name in ("cc", "gcc", "clang"):
        if shutil.which(name):
            return name
    return None


# ============================================================================ tensors in C
@dataclass
class _Ref:
    """Where a tensor's elements live: ``base[off + sum(i_d * stride_d)]``."""

    base: str
    dtype: torch.dtype
    shape: Tuple[int, ...]
    stride: Tuple[int, ...]
    off: int

    @property
    def ctype(self) -> str:
        return _CTYPES[self.dtype]

    def at(self, idx: Sequence[str], out_shape: Optional[Sequence[int]] = None) -> str:
        """The C lvalue at loop indices ``idx`` (one per dim of ``out_shape``, broadcast from the right)."""
        n = len(out_shape) if out_shape is not None else len(self.shape)
        lead = n - len(self.shape)
        terms = [str(self.off)] if self.off else []
        for d, (size, st) in enumerate(zip(self.shape, self.stride)):
            if size == 1 or st == 0:
                continue
            v = idx[d + lead]
            terms.append(v if st == 1 else f"{v}*{st}")
        return f"{self.base}[{' + '.join(terms) if terms else '0'}]"


def _literal(v, dtype: torch.dtype) -> str:
    """A C literal of Python number ``v`` in ``dtype`` (floats in hexadecimal: exact)."""
    if isinstance(v, bool):
        v = int(v)
    if dtype.is_floating_point:
        v = float(v)
        if math.isnan(v):
            return "NAN"
        if math.isinf(v):
            return "INFINITY" if v > 0 else "(-INFINITY)"
        if dtype == torch.float32:
            v = float(torch.tensor(v, dtype=torch.float32))
            return f"((float){v.hex()})"
        return f"({v.hex()})"
    if dtype == torch.bool:
        return "1" if v else "0"
    v = int(v)
    if v == -2 ** 63:
        return "INT64_MIN"
    return f"((int64_t){v}LL)" if dtype == torch.int64 else f"(({_CTYPES[dtype]}){v})"


def _loops(shape: Sequence[int], var: str = "i") -> Tuple[List[str], List[str]]:
    """``(opening lines, index names)`` of a loop nest over ``shape`` (dims of size 1 get index 0)."""
    lines, names, depth = [], [], 0
    for d, n in enumerate(shape):
        if n == 1:
            names.append("0")
            continue
        nm = f"{var}{d}"
        names.append(nm)
        lines.append("  " * depth + f"for (int64_t {nm} = 0; {nm} < {n}; ++{nm}) {{")
        depth += 1
    return lines, names


def _checked_index(var: str, expr: str, size: int, depth: int) -> List[str]:
    """C lines reading index ``expr`` into ``var``, negative indices counted from the end; out of range:
    the kernel's error flag is set and 0 used (the driver then raises ``IndexError``)."""
    pad = "  " * depth
    return [pad + f"int64_t {var} = (int64_t){expr};", pad + f"if ({var} < 0) {var} += {size};",
            pad + f"if ({var} < 0 || {var} >= {size}) {{ *err = 1; {var} = 0; }}"]


def _close(lines: List[str], opened: int) -> None:
    for d in reversed(range(opened)):
        lines.append("  " * d + "}")


def _nloops(lines: List[str]) -> int:
    return sum(1 for ln in lines if ln.lstrip().startswith("for ("))


# ============================================================================ ops
def _promote(*vals) -> torch.dtype:
    """The dtype torch computes a binary/ternary op in (tensors by dtype and dimensionality, numbers)."""
    args = []
    for v in vals:
        if isinstance(v, _Ref):
            args.append(torch.empty((1,) * len(v.shape), dtype=v.dtype) if v.shape else torch.empty((), dtype=v.dtype))
        else:
            args.append(v)
    out = args[0] if isinstance(args[0], torch.Tensor) else torch.tensor(args[0])
    for a in args[1:]:
        out = torch.empty((1,) * max(out.ndim, getattr(a, "ndim", 0)) if (out.ndim or getattr(a, "ndim", 0)) else (),
                          dtype=torch.result_type(out, a))
    return out.dtype


def _val(v, idx, shape, ct: str, dtype: torch.dtype) -> str:
    """Operand ``v`` (a :class:`_Ref` or a number) read at ``idx`` as C type ``ct``."""
    if isinstance(v, _Ref):
        x = v.at(idx, shape)
        return x if v.ctype == ct and v.dtype != torch.bool else f"(({ct}){x})"
    return _literal(v, dtype)


def _f(dtype: torch.dtype, name: str) -> str:
    return name + ("f" if dtype == torch.float32 else "")


def _pow_scalar(x, e, dt):
    # ATen's pow(Tensor, Scalar) special cases (pow_tensor_scalar_optimized_kernel and pow_out)
    e = float(e)
    if e == 2.0:
        return f"({x}*{x})"
    if e == 3.0:
        return f"({x}*{x}*{x})"
    if e == 0.5:
        return f"{_f(dt, 'sqrt')}({x})"
    if e == -0.5:
        return f"(1/{_f(dt, 'sqrt')}({x}))"
    if e == -1.0:
        return f"(1/{x})"
    if e == -2.0:
        return f"(1/({x}*{x}))"
    if e == 1.0:
        return f"({x})"
    if e == 0.0:
        return "1"
    return f"{_f(dt, 'pow')}({x}, {_literal(e, dt)})"


_ELEMENTWISE_1 = {
    _aten.neg.default: lambda x, dt: f"(-{x})",
    _aten.abs.default: lambda x, dt: f"{_f(dt, 'fabs')}({x})" if dt.is_floating_point else f"({x} < 0 ? -{x} : {x})",
    _aten.sin.default: lambda x, dt: f"{_f(dt, 'sin')}({x})",
    _aten.cos.default: lambda x, dt: f"{_f(dt, 'cos')}({x})",
    _aten.tan.default: lambda x, dt: f"{_f(dt, 'tan')}({x})",
    _aten.exp.default: lambda x, dt: f"{_f(dt, 'exp')}({x})",
    _aten.expm1.default: lambda x, dt: f"{_f(dt, 'expm1')}({x})",
    _aten.log1p.default: lambda x, dt: f"{_f(dt, 'log1p')}({x})",
    _aten.exp2.default: lambda x, dt: f"{_f(dt, 'exp2')}({x})",
    _aten.asin.default: lambda x, dt: f"{_f(dt, 'asin')}({x})",
    _aten.acos.default: lambda x, dt: f"{_f(dt, 'acos')}({x})",
    _aten.sinh.default: lambda x, dt: f"{_f(dt, 'sinh')}({x})",
    _aten.cosh.default: lambda x, dt: f"{_f(dt, 'cosh')}({x})",
    _aten.log.default: lambda x, dt: f"{_f(dt, 'log')}({x})",
    _aten.sqrt.default: lambda x, dt: f"{_f(dt, 'sqrt')}({x})",
    _aten.rsqrt.default: lambda x, dt: f"(1/{_f(dt, 'sqrt')}({x}))",
    _aten.tanh.default: lambda x, dt: f"{_f(dt, 'tanh')}({x})",
    _aten.atan.default: lambda x, dt: f"{_f(dt, 'atan')}({x})",
    _aten.sigmoid.default: lambda x, dt: f"(1/(1+{_f(dt, 'exp')}(-{x})))",
    _aten.reciprocal.default: lambda x, dt: f"(1/{x})",
    _aten.round.default: lambda x, dt: f"{_f(dt, 'nearbyint')}({x})" if dt.is_floating_point else f"({x})",
    _aten.floor.default: lambda x, dt: f"{_f(dt, 'floor')}({x})" if dt.is_floating_point else f"({x})",
    _aten.ceil.default: lambda x, dt: f"{_f(dt, 'ceil')}({x})" if dt.is_floating_point else f"({x})",
    _aten.trunc.default: lambda x, dt: f"{_f(dt, 'trunc')}({x})" if dt.is_floating_point else f"({x})",
    _aten.sign.default: lambda x, dt: f"(({x} > 0) - ({x} < 0))",  # NaN -> 0, as torch 2.13 on CPU
    _aten.sgn.default: lambda x, dt: f"(({x} > 0) - ({x} < 0))",  # sign for real dtypes (|x|'s derivative)
    _aten.bitwise_not.default: lambda x, dt: f"(!{x})" if dt == torch.bool else f"(~{x})",
    _aten.logical_not.default: lambda x, dt: f"(!{x})",
    _aten.isnan.default: lambda x, dt: f"isnan({x})" if dt.is_floating_point else "0",
    _aten.isinf.default: lambda x, dt: f"isinf({x})" if dt.is_floating_point else "0",
    _aten.isfinite.default: lambda x, dt: f"isfinite({x})" if dt.is_floating_point else "1",
}
#: unary ops whose result is bool while the operand keeps its own type
_PREDICATES_1 = {_aten.isnan.default, _aten.isinf.default, _aten.isfinite.default, _aten.logical_not.default}


def _maxmin(a, b, dt, op):
    if dt.is_floating_point:
        return f"((isnan({a}) || isnan({b})) ? NAN : ({a} {op} {b} ? {a} : {b}))"
    return f"({a} {op} {b} ? {a} : {b})"


def _floordiv(a, b, dt):
    return f"na_floordiv_{_SHORT[dt]}({a}, {b})"


def _remainder(a, b, dt):
    return f"na_rem_{_SHORT[dt]}({a}, {b})"


_ELEMENTWISE_2 = {
    "add": lambda a, b, dt: f"({a} + {b})",
    "sub": lambda a, b, dt: f"({a} - {b})",
    "mul": lambda a, b, dt: f"({a} * {b})",
    "div": lambda a, b, dt: f"({a} / {b})",
    "maximum": lambda a, b, dt: _maxmin(a, b, dt, ">"),
    "minimum": lambda a, b, dt: _maxmin(a, b, dt, "<"),
    "floor_divide": _floordiv,
    "remainder": _remainder,
    "bitwise_and": lambda a, b, dt: f"({a} & {b})",
    "bitwise_or": lambda a, b, dt: f"({a} | {b})",
    "bitwise_xor": lambda a, b, dt: f"({a} ^ {b})",
    "logical_and": lambda a, b, dt: f"({a} && {b})",
    "logical_or": lambda a, b, dt: f"({a} || {b})",
    "__lshift__": lambda a, b, dt: f"({a} << {b})",
    "__rshift__": lambda a, b, dt: f"({a} >> {b})",
    "atan2": lambda a, b, dt: f"{_f(dt, 'atan2')}({a}, {b})",
    "pow": lambda a, b, dt: f"{_f(dt, 'pow')}({a}, {b})",
    "tanh_backward": lambda a, b, dt: f"({a} * (1 - {b} * {b}))",
    "rsub": lambda a, b, dt: f"({b} - {a})",
}
_COMPARE = {"eq": "==", "ne": "!=", "ge": ">=", "gt": ">", "le": "<=", "lt": "<"}
_LOGICAL = {"logical_and", "logical_or"}

_VIEWS = {_aten.view.default, _aten._unsafe_view.default, _aten.slice.Tensor, _aten.select.int,
          _aten.expand.default, _aten.permute.default, _aten.t.default, _aten.transpose.int, _aten.squeeze.dim,
          _aten.squeeze.dims, _aten.squeeze.default, _aten.unsqueeze.default, _aten.alias.default,
          _aten.diagonal.default, _aten.as_strided.default, _aten.detach.default, _aten.reshape.default,
          _aten.view_as_real.default if hasattr(_aten, "view_as_real") else _aten.alias.default}
_LIST_VIEWS = {_aten.unbind.int, _aten.split.Tensor, _aten.split_with_sizes.default, _aten.chunk.default}
_FILLS = {_aten.ones_like.default: 1, _aten.zeros_like.default: 0, _aten.full_like.default: None,
          _aten.full.default: None, _aten.zeros.default: 0, _aten.ones.default: 1, _aten.scalar_tensor.default: None,
          _aten.empty.memory_format: 0, _aten.empty_like.default: 0, _aten.new_zeros.default: 0,
          _aten.new_ones.default: 1, _aten.new_full.default: None, _aten.new_empty.default: 0,
          _aten.empty_strided.default: 0}
_COPIES = {_aten._to_copy.default, _aten.clone.default, _aten.lift_fresh_copy.default, _aten.copy.default,
           _aten.contiguous.default if hasattr(_aten, "contiguous") else _aten.clone.default}
_REDUCTIONS = {_aten.sum.dim_IntList, _aten.sum.default, _aten.amax.default, _aten.amin.default, _aten.any.dim,
               _aten.any.default, _aten.all.dim, _aten.all.default, _aten.linalg_vector_norm.default,
               _aten.argmax.default, _aten.argmin.default, _aten.mean.dim, _aten.mean.default, _aten.prod.dim_int,
               _aten.any.dims, _aten.all.dims}
_OTHER = {_aten.cat.default, _aten.stack.default, _aten.where.self, _aten.index.Tensor, _aten.gather.default,
          _aten.index_select.default, _aten.flip.default,
          _aten.arange.default, _aten.arange.start, _aten.arange.start_step, _aten.mm.default, _aten.bmm.default,
          _aten.addmm.default, _aten.mv.default, _aten.clamp.default, _aten.clamp.Tensor, _aten.clamp_min.default, _aten.clamp_max.default,
          _aten.pow.Tensor_Scalar, _aten.pow.Tensor_Tensor, _aten.pow.Scalar, _aten.where.ScalarSelf,
          _aten.where.ScalarOther, _aten.where.Scalar, operator.getitem, _aten._linalg_eigh.default, _aten._linalg_solve_ex.default,
          _aten._linalg_check_errors.default, _aten._linalg_det.default, _aten.min.dim, _aten.max.dim,
          _aten.select_backward.default, _aten.slice_backward.default}
#: In-place writes translated (into a buffer the step made: :meth:`_Gen.copy_into`).
_IN_PLACE = {_aten.copy_.default, _aten.fill_.Tensor, _aten.fill_.Scalar}


def _binary_name(target) -> Optional[str]:
    name = target._schema.name.split("::")[1] if hasattr(target, "_schema") else ""
    if name in _ELEMENTWISE_2 or name in _COMPARE:
        return name
    return None


def supported(target) -> bool:
    """Whether the C kernel translates the graph operation ``target``."""
    if target in _VIEWS or target in _LIST_VIEWS or target in _FILLS or target in _COPIES or target in _REDUCTIONS:
        return True
    if target in _ELEMENTWISE_1 or target in _OTHER or target in _IN_PLACE:
        return True
    return hasattr(target, "_schema") and _binary_name(target) is not None and not target._schema.is_mutable


# ============================================================================ workspace planning
class _Workspace:
    """First-fit buffers per dtype, each freed after its last reader."""

    def __init__(self):
        self.top: Dict[torch.dtype, int] = {}
        self.free: Dict[torch.dtype, List[Tuple[int, int]]] = {}

    def alloc(self, dtype: torch.dtype, n: int) -> int:
        n = max(1, int(n))
        fl = self.free.setdefault(dtype, [])
        for j, (o, s) in enumerate(fl):
            if s >= n:
                if s == n:
                    fl.pop(j)
                else:
                    fl[j] = (o + n, s - n)
                return o
        o = self.top.get(dtype, 0)
        self.top[dtype] = o + n
        return o

    def release(self, dtype: torch.dtype, off: int, n: int) -> None:
        fl = self.free.setdefault(dtype, [])
        fl.append((off, max(1, int(n))))
        fl.sort()
        merged: List[Tuple[int, int]] = []
        for o, s in fl:
            if merged and merged[-1][0] + merged[-1][1] == o:
                merged[-1] = (merged[-1][0], merged[-1][1] + s)
            else:
                merged.append((o, s))
        self.free[dtype] = merged


def _aliases(a: Tensor, b: Tensor) -> bool:
    """Whether two (fake) tensors share a storage."""
    from torch.multiprocessing.reductions import StorageWeakRef

    return StorageWeakRef(a.untyped_storage()) == StorageWeakRef(b.untyped_storage())


def _extent(v: Tensor) -> int:
    """Elements of storage a tensor of this shape/strides/offset spans."""
    if v.numel() == 0:
        return 0
    return int(v.storage_offset()) + 1 + sum((s - 1) * st for s, st in zip(v.shape, v.stride()))


# ============================================================================ LAPACK
#: LAPACK routines the kernel may call ``(routine, dtype)``, in the order :func:`lapack_pointers` hands
#: them to ``na_set_lapack``; the C name is ``na_<routine>_<dtype>`` (``na_syevd_f64``).
_LAPACK = tuple((r, dt) for r in ("syevd", "getrf", "getrs") for dt in (torch.float64, torch.float32))
#: Their C signatures (``{t}``: the element type), as torch declares them.
_LAPACK_SIG = {
    "syevd": "const char*, const char*, const int*, {t}*, const int*, {t}*, {t}*, const int*, int*, const int*, int*",
    "getrf": "const int*, const int*, {t}*, const int*, int*, int*",
    "getrs": "const char*, const int*, const int*, const {t}*, const int*, const int*, {t}*, const int*, int*",
}


def _symbol(routine: str, dtype: torch.dtype) -> str:
    return ("d" if dtype == torch.float64 else "s") + routine + "_"


@functools.lru_cache(maxsize=1)
def _torch_lapack():
    """torch's CPU library as a ``ctypes`` handle (the process has it loaded: the same routines torch calls)."""
    path = os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so")
    if not os.path.exists(path):
        raise UnsupportedOp(f"LAPACK: torch's CPU library is not at {path}")
    return ctypes.CDLL(path)


def lapack_pointers() -> List[int]:
    """Addresses of :data:`_LAPACK`'s routines in torch's CPU library (0 for one it does not export)."""
    lib = _torch_lapack()
    out = []
    for routine, dt in _LAPACK:
        try:
            out.append(ctypes.cast(getattr(lib, _symbol(routine, dt)), ctypes.c_void_p).value or 0)
        except AttributeError:
            out.append(0)
    return out


def syevd_workspace(dtype: torch.dtype, n: int) -> Tuple[int, int]:
    """``(lwork, liwork)`` of ``?syevd`` with ``jobz = 'N'`` for an ``n x n`` matrix: LAPACK's own workspace
    query, as torch makes it before its calls."""
    if dtype not in (torch.float64, torch.float32):
        raise UnsupportedOp(f"eigenvalues of dtype {dtype}")
    name = _symbol("syevd", dtype)
    try:
        fn = getattr(_torch_lapack(), name)
    except AttributeError:
        raise UnsupportedOp(f"LAPACK: torch's CPU library does not export {name}") from None
    ct = ctypes.c_double if dtype == torch.float64 else ctypes.c_float
    N, m1, info = ctypes.c_int(n), ctypes.c_int(-1), ctypes.c_int(0)
    a, w, wq = (ct * max(1, n * n))(), (ct * max(1, n))(), (ct * 1)()
    iwq = (ctypes.c_int * 1)()
    fn(b"N", b"L", ctypes.byref(N), a, ctypes.byref(N), w, wq, ctypes.byref(m1), iwq, ctypes.byref(m1),
       ctypes.byref(info))
    if info.value != 0:
        raise UnsupportedOp(f"LAPACK: {name} workspace query failed (info {info.value})")
    return max(1, int(wq[0])), max(1, int(iwq[0]))


# ============================================================================ the generator
_PRELUDE = r"""
#include <stdint.h>
#include <math.h>
#include <string.h>
static inline int64_t na_floordiv_i64(int64_t a, int64_t b) { int64_t q = a / b; if ((a % b != 0) && ((a < 0) != (b < 0))) q -= 1; return q; }
static inline int64_t na_rem_i64(int64_t a, int64_t b) { int64_t r = a % b; if (r != 0 && ((r < 0) != (b < 0))) r += b; return r; }
static inline int32_t na_floordiv_i32(int32_t a, int32_t b) { int32_t q = a / b; if ((a % b != 0) && ((a < 0) != (b < 0))) q -= 1; return q; }
static inline int32_t na_rem_i32(int32_t a, int32_t b) { int32_t r = a % b; if (r != 0 && ((r < 0) != (b < 0))) r += b; return r; }
static inline double na_rem_f64(double a, double b) { double m = fmod(a, b); if (m != 0 && ((b < 0) != (m < 0))) m += b; return m; }
static inline float na_rem_f32(float a, float b) { float m = fmodf(a, b); if (m != 0 && ((b < 0) != (m < 0))) m += b; return m; }
static inline double na_floordiv_f64(double a, double b) {
  if (b == 0) return a / b;
  double mod = fmod(a, b); double div = (a - mod) / b;
  if ((mod != 0) && ((b < 0) != (mod < 0))) div -= 1.0;
  double fd; if (div != 0) { fd = floor(div); if (div - fd > 0.5) fd += 1.0; } else { fd = copysign(0.0, a / b); }
  return fd; }
static inline float na_floordiv_f32(float a, float b) {
  if (b == 0) return a / b;
  float mod = fmodf(a, b); float div = (a - mod) / b;
  if ((mod != 0) && ((b < 0) != (mod < 0))) div -= 1.0f;
  float fd; if (div != 0) { fd = floorf(div); if (div - fd > 0.5f) fd += 1.0f; } else { fd = copysignf(0.0f, a / b); }
  return fd; }
"""


class _Gen:
    def __init__(self, gm: torch.fx.GraphModule):
        self.gm = gm
        self.refs: Dict[torch.fx.Node, object] = {}
        self.lines: List[List[str]] = []  # one block of C per node
        self.ws = _Workspace()
        self.storage_of: Dict[torch.fx.Node, torch.fx.Node] = {}  # node -> node owning its storage
        self.owned: Dict[torch.fx.Node, Tuple[torch.dtype, int, int]] = {}  # owner -> (dtype, off, n)
        self.last_use: Dict[torch.fx.Node, int] = {}
        self.inputs: List[torch.fx.Node] = []
        self.lapack: set = set()  # the LAPACK routines the kernel calls: {(routine, dtype)}

    # ---------------------------------------------------------------- helpers
    def fail(self, n, why: str):
        where = where_text(n.meta.get("where"))
        raise UnsupportedOp(f"{why} ({n.target} at node {n.name}" + (f", {where})" if where else ")"))

    def ref(self, a):
        if isinstance(a, torch.fx.Node):
            r = self.refs[a]
            if not isinstance(r, _Ref):
                raise UnsupportedOp(f"node {a.name} is not a tensor")
            return r
        return a

    def fresh(self, n, val: Tensor) -> _Ref:
        if val.dtype not in _CTYPES:
            self.fail(n, f"dtype {val.dtype}")
        size = _extent(val)
        off = self.ws.alloc(val.dtype, size)
        self.owned[n] = (val.dtype, off, size)
        self.storage_of[n] = n
        r = _Ref(f"w_{_SHORT[val.dtype]}", val.dtype, tuple(val.shape), tuple(val.stride()), off)
        self.refs[n] = r
        return r

    def emit(self, lines: List[str]) -> None:
        self.lines.append(["  {", *("    " + ln for ln in lines), "  }"])

    def elementwise(self, out: _Ref, expr_at) -> None:
        """One loop nest over ``out``: ``out[i] = expr_at(idx)``."""
        lines, idx = _loops(out.shape)
        depth = _nloops(lines)
        lines.append("  " * depth + f"{out.at(idx)} = ({out.ctype})({expr_at(idx)});")
        _close(lines, depth)
        self.emit(lines)

    # ---------------------------------------------------------------- node kinds
    def view(self, n, base_node, val: Tensor):
        base = self.refs[base_node]
        root = self.storage_of[base_node]
        self.storage_of[n] = root
        # storage offsets are absolute in the base storage: rebase on the root buffer's start
        start = base.off - self._meta(base_node).storage_offset()
        self.refs[n] = _Ref(base.base, val.dtype, tuple(val.shape), tuple(val.stride()),
                            start + int(val.storage_offset()))

    def _meta(self, n) -> Tensor:
        v = n.meta.get("val")
        if not isinstance(v, torch.Tensor):
            raise UnsupportedOp(f"node {n.name} has no tensor meta")
        return v

    def node(self, n, pos: int):
        t = n.target
        val = n.meta.get("val")
        args = n.args
        kw = n.kwargs
        if t is operator.getitem:
            src, i = args
            sv = self.refs[src]
            if isinstance(sv, list):
                self.refs[n] = sv[i]
                self.storage_of[n] = self.storage_of[src]
                return
            self.fail(n, "getitem of a non-list")
        if t in _IN_PLACE:
            return self.copy_into(n)
        if isinstance(t, torch._ops.OpOverload) and t._schema.is_mutable:
            self.fail(n, "in-place operation")
        if t in _VIEWS:
            if t is _aten.reshape.default and not _aliases(val, self._meta(args[0])):
                return self.reshape_copy(n, val)
            return self.view(n, args[0], val)
        if t in _LIST_VIEWS:
            base = self.refs[args[0]]
            bval = self._meta(args[0])
            start = base.off - bval.storage_offset()
            self.refs[n] = [_Ref(base.base, v.dtype, tuple(v.shape), tuple(v.stride()), start + int(v.storage_offset()))
                            for v in val]
            self.storage_of[n] = self.storage_of[args[0]]
            return
        if t is _aten._linalg_eigh.default:
            return self.eigvalsh(n, val)
        if t is _aten._linalg_solve_ex.default:
            return self.solve(n, val)
        if t is _aten._linalg_check_errors.default:
            return self.check_errors(n)
        if t is _aten._linalg_det.default:
            return self.det(n, val)
        if t in (_aten.min.dim, _aten.max.dim):
            return self.minmax_dim(n, val)
        if not isinstance(val, torch.Tensor):
            self.fail(n, "an operation without one tensor result")
        if t in _FILLS:
            out = self.fresh(n, val)
            fill = _FILLS[t]
            if fill is None:  # the value is an argument: scalar_tensor(v), full(size, v), full_like(x, v), new_full(x, size, v)
                fill = args[{_aten.scalar_tensor.default: 0, _aten.new_full.default: 2}.get(t, 1)]
            if isinstance(fill, torch.fx.Node):
                self.fail(n, "a fill value that is a tensor")
            return self.elementwise(out, lambda idx: _literal(fill, val.dtype))
        if t in _COPIES:
            src = self.ref(args[1] if t is _aten.copy.default else args[0])
            out = self.fresh(n, val)
            return self.elementwise(out, lambda idx: self._cast(src, idx, out))
        if t in _ELEMENTWISE_1:
            x = self.ref(args[0])
            out = self.fresh(n, val)
            dt = x.dtype if t in _PREDICATES_1 else val.dtype
            ct = _CTYPES[dt]
            return self.elementwise(out, lambda idx: _ELEMENTWISE_1[t](_val(x, idx, out.shape, ct, dt), dt))
        if t in (_aten.pow.Tensor_Scalar,):
            x = self.ref(args[0])
            out = self.fresh(n, val)
            ct = _CTYPES[val.dtype]
            return self.elementwise(out, lambda idx: _pow_scalar(_val(x, idx, out.shape, ct, val.dtype), args[1],
                                                                val.dtype))
        if t in (_aten.clamp_min.default, _aten.clamp_max.default, _aten.clamp.default, _aten.clamp.Tensor):
            return self.clamp(n, val)
        if t in (_aten.where.self, _aten.where.ScalarSelf, _aten.where.ScalarOther, _aten.where.Scalar):
            c, a, b = (self.ref(x) for x in args)
            out = self.fresh(n, val)
            ct = _CTYPES[val.dtype]
            return self.elementwise(out, lambda idx: f"({_val(c, idx, out.shape, 'uint8_t', torch.bool)} ? "
                                                     f"{_val(a, idx, out.shape, ct, val.dtype)} : "
                                                     f"{_val(b, idx, out.shape, ct, val.dtype)})")
        if t in _REDUCTIONS:
            return self.reduction(n, val)
        if t is _aten.cat.default:
            return self.cat(n, val, [self.ref(x) for x in args[0]], args[1] if len(args) > 1 else kw.get("dim", 0))
        if t is _aten.stack.default:
            return self.stack(n, val, [self.ref(x) for x in args[0]], args[1] if len(args) > 1 else kw.get("dim", 0))
        if t is _aten.index.Tensor:
            return self.index(n, val)
        if t is _aten.gather.default:
            return self.gather(n, val)
        if t is _aten.index_select.default:
            return self.index_select(n, val)
        if t is _aten.flip.default:
            x = self.ref(n.args[0])
            dims = {d % len(x.shape) for d in n.args[1]}
            out = self.fresh(n, val)
            return self.elementwise(out, lambda idx: x.at([f"({x.shape[d] - 1} - {i})" if d in dims and i != "0" else i
                                                           for d, i in enumerate(idx)]))
        if t in (_aten.arange.default, _aten.arange.start, _aten.arange.start_step):
            return self.arange(n, val)
        if t in (_aten.select_backward.default, _aten.slice_backward.default):
            return self.view_backward(n, val)
        if t in (_aten.mm.default, _aten.bmm.default, _aten.mv.default, _aten.addmm.default):
            return self.matmul(n, val)
        name = _binary_name(t) if hasattr(t, "_schema") else None
        if name is not None:
            return self.binary(n, val, name)
        self.fail(n, "operation not translated to C")

    def copy_into(self, n):
        """``dst.copy_(src)`` / ``dst.fill_(v)`` (``dst[:, j] = v`` in a block): the value broadcast and
        cast into ``dst``'s elements in place, where ``dst`` views a buffer the step made (a write into
        an input or a constant is refused).  Nodes run in graph order, so readers before it see the old
        values and readers after it the new ones, as eagerly."""
        dst_node, src_node = n.args[0], n.args[1]
        root = self.storage_of.get(dst_node)
        if root is None or root not in self.owned:
            self.fail(n, "a write into an input or a constant")
        dst = self.ref(dst_node)
        self.refs[n] = dst
        self.storage_of[n] = root
        if not isinstance(src_node, torch.fx.Node):  # fill_.Scalar
            return self.elementwise(dst, lambda idx: _literal(src_node, dst.dtype))
        src = self.ref(src_node)
        if _aliases(self._meta(src_node), self._meta(dst_node)):
            self.fail(n, "a copy within one buffer")
        return self.elementwise(dst, lambda idx: self._cast(src, idx, dst))

    def _cast(self, src: _Ref, idx, out: _Ref) -> str:
        return _conv(src.at(idx, out.shape), src.dtype, out.dtype)

    def binary(self, n, val, name):
        a, b = self.ref(n.args[0]), self.ref(n.args[1]) if len(n.args) > 1 else None
        if b is None:
            self.fail(n, "binary op without a second operand")
        alpha = n.kwargs.get("alpha", n.args[2] if len(n.args) > 2 and name in ("add", "sub", "rsub") else 1)
        out = self.fresh(n, val)
        if name in _COMPARE:
            dt = _promote(a, b)
            ct = _CTYPES[dt]
            op = _COMPARE[name]
            return self.elementwise(out, lambda idx: f"({_val(a, idx, out.shape, ct, dt)} {op} "
                                                     f"{_val(b, idx, out.shape, ct, dt)})")
        dt = val.dtype if name not in _LOGICAL else _promote(a, b)
        ct = _CTYPES[dt]
        fn = _ELEMENTWISE_2[name]

        def expr(idx):
            xa, xb = _val(a, idx, out.shape, ct, dt), _val(b, idx, out.shape, ct, dt)
            if alpha != 1 and name in ("add", "sub"):
                xb = f"({_literal(alpha, dt)} * {xb})"
            if alpha != 1 and name == "rsub":
                xa = f"({_literal(alpha, dt)} * {xa})"
            if dt == torch.bool and name in ("add", "mul"):
                return f"({xa} {'|' if name == 'add' else '&'} {xb})"
            return fn(xa, xb, dt)

        return self.elementwise(out, expr)

    def clamp(self, n, val):
        t = n.target
        x = self.ref(n.args[0])
        lo = hi = None
        if t is _aten.clamp_min.default:
            lo = n.args[1]
        elif t is _aten.clamp_max.default:
            hi = n.args[1]
        else:
            lo = n.args[1] if len(n.args) > 1 else n.kwargs.get("min")
            hi = n.args[2] if len(n.args) > 2 else n.kwargs.get("max")
        if t is _aten.clamp.Tensor:
            return self.clamp_tensor(n, val, x, lo, hi)
        if isinstance(lo, torch.fx.Node) or isinstance(hi, torch.fx.Node):
            self.fail(n, "clamp bounds that are tensors")
        out = self.fresh(n, val)
        dt = val.dtype
        ct = _CTYPES[dt]

        def expr(idx):
            e = _val(x, idx, out.shape, ct, dt)
            if lo is not None:
                L = _literal(lo, dt)
                e = f"({e} < {L} ? {L} : {e})" if not dt.is_floating_point else f"(isnan({e}) ? {e} : ({e} < {L} ? {L} : {e}))"
            if hi is not None:
                H = _literal(hi, dt)
                e = f"({e} > {H} ? {H} : {e})" if not dt.is_floating_point else f"(isnan({e}) ? {e} : ({e} > {H} ? {H} : {e}))"
            return e

        # torch: clamp(x, lo, hi) = min(max(x, lo), hi)
        return self.elementwise(out, expr)

    def clamp_tensor(self, n, val, x, lo, hi):
        """``clamp(x, min=lo, max=hi)`` with tensor bounds (broadcast), as ATen's kernels round it: a NaN
        in any operand gives NaN; both bounds: ``m = x < lo ? lo : x``, then ``hi < m ? hi : m``; the
        lower bound alone ``x < lo ? lo : x``; the upper alone ``x < hi ? x : hi`` (torch's scalar
        loop; checked against torch on every triple of NaN, -2, ±0, 1 and inf.  The sign of a zero result
        where two operands tie, -0 against +0, is torch's own layout-dependent choice: its vectorized
        loop gives the other one)."""
        L = self.ref(lo) if isinstance(lo, torch.fx.Node) else lo
        H = self.ref(hi) if isinstance(hi, torch.fx.Node) else hi
        out = self.fresh(n, val)
        dt = val.dtype
        ct = _CTYPES[dt]

        def expr(idx):
            e = _val(x, idx, out.shape, ct, dt)
            ops = [e]
            if L is not None and H is not None:
                lv, hv = _val(L, idx, out.shape, ct, dt), _val(H, idx, out.shape, ct, dt)
                m = f"({e} < {lv} ? {lv} : {e})"
                r = f"({hv} < {m} ? {hv} : {m})"
                ops += [lv, hv]
            elif L is not None:
                lv = _val(L, idx, out.shape, ct, dt)
                r = f"({e} < {lv} ? {lv} : {e})"
                ops.append(lv)
            elif H is not None:
                hv = _val(H, idx, out.shape, ct, dt)
                r = f"({e} < {hv} ? {e} : {hv})"
                ops.append(hv)
            else:
                self.fail(n, "clamp without bounds")
            if dt.is_floating_point:
                r = f"(({' || '.join(f'isnan({o})' for o in ops)}) ? NAN : {r})"
            return r

        return self.elementwise(out, expr)

    def reduction(self, n, val):
        t = n.target
        x = self.ref(n.args[0])
        nd = len(x.shape)
        a, kw = n.args, n.kwargs
        keep = False
        ord_ = 2.0
        arg_like = t in (_aten.argmax.default, _aten.argmin.default)
        if t in (_aten.sum.default, _aten.any.default, _aten.all.default, _aten.mean.default):
            dims = None
        elif t is _aten.linalg_vector_norm.default:
            ord_ = float(a[1] if len(a) > 1 else kw.get("ord", 2))
            dims = a[2] if len(a) > 2 else kw.get("dim")
            keep = a[3] if len(a) > 3 else kw.get("keepdim", False)
        else:
            dims = a[1] if len(a) > 1 else kw.get("dim")
            keep = a[2] if len(a) > 2 else kw.get("keepdim", False)
        if arg_like and dims is None and nd > 1:
            self.fail(n, "argmax over a flattened tensor of several dims")
        if dims is None or (isinstance(dims, (list, tuple)) and len(dims) == 0 and
                            t in (_aten.sum.dim_IntList, _aten.mean.dim)):
            dims = list(range(nd))
        if isinstance(dims, int):
            dims = [dims]
        red = sorted({d % nd for d in dims}) if nd else []
        kept = [d for d in range(nd) if d not in red]
        out = self.fresh(n, val)
        acc_t = x.dtype if arg_like else val.dtype
        ct = _CTYPES[acc_t]
        is_float = acc_t.is_floating_point
        if t in (_aten.sum.dim_IntList, _aten.sum.default, _aten.mean.dim, _aten.mean.default):
            init, upd = "0", "acc = acc + v;"
        elif t is _aten.prod.dim_int:
            init, upd = "1", "acc = acc * v;"
        elif t in (_aten.amax.default, _aten.amin.default):
            op = ">" if t is _aten.amax.default else "<"
            init = ("(-INFINITY)" if op == ">" else "INFINITY") if is_float else ("INT64_MIN" if op == ">" else "INT64_MAX")
            upd = f"if (isnan(v) || v {op} acc) acc = v;" if is_float else f"if (v {op} acc) acc = v;"
        elif t in (_aten.any.dim, _aten.any.default, _aten.any.dims):
            init, upd = "0", "acc = acc | (v != 0);"
        elif t in (_aten.all.dim, _aten.all.default, _aten.all.dims):
            init, upd = "1", "acc = acc & (v != 0);"
        elif t is _aten.linalg_vector_norm.default:
            if ord_ == 2:
                init, upd = "0", "acc = acc + v * v;"
            elif ord_ == 1:
                init, upd = "0", f"acc = acc + {_f(acc_t, 'fabs')}(v);"
            elif math.isinf(ord_) and ord_ > 0:
                init, upd = "0", f"{{ {ct} a_ = {_f(acc_t, 'fabs')}(v); if (isnan(a_) || a_ > acc) acc = a_; }}"
            else:
                self.fail(n, f"vector norm of order {ord_}")
        elif arg_like:
            op = ">" if t is _aten.argmax.default else "<"
            init = ("(-INFINITY)" if op == ">" else "INFINITY") if is_float else ("INT64_MIN" if op == ">" else "INT64_MAX")
            pos = f"r{red[0]}" if red and x.shape[red[0]] != 1 else "0"
            if is_float:
                upd = (f"if (!nan_ && (isnan(v) || v {op} acc)) {{ acc = v; arg = {pos}; if (isnan(v)) nan_ = 1; }}")
            else:
                upd = f"if (v {op} acc) {{ acc = v; arg = {pos}; }}"
        else:
            self.fail(n, "reduction")
        idx = ["0"] * nd
        lines: List[str] = []
        depth = 0
        for d in kept:
            if x.shape[d] != 1:
                idx[d] = f"i{d}"
                lines.append("  " * depth + f"for (int64_t i{d} = 0; i{d} < {x.shape[d]}; ++i{d}) {{")
                depth += 1
        outer = depth
        lines.append("  " * depth + f"{ct} acc = {init};" + (" int64_t arg = 0; int nan_ = 0;" if arg_like else ""))
        for d in red:
            if x.shape[d] != 1:
                idx[d] = f"r{d}"
                lines.append("  " * depth + f"for (int64_t r{d} = 0; r{d} < {x.shape[d]}; ++r{d}) {{")
                depth += 1
        lines.append("  " * depth + f"{{ {ct} v = ({ct}){x.at(idx)}; {upd} }}")
        for d in reversed(range(outer, depth)):
            lines.append("  " * d + "}")
        depth = outer
        oidx = [idx[d] if d in kept else "0" for d in range(nd)] if keep else [idx[d] for d in kept]
        o = out.at(oidx)
        if t in (_aten.mean.dim, _aten.mean.default):
            cnt = int(math.prod(x.shape[d] for d in red))
            res = f"acc / {_literal(cnt, acc_t)}"
        elif t is _aten.linalg_vector_norm.default and ord_ == 2:
            res = f"{_f(acc_t, 'sqrt')}(acc)"
        elif arg_like:
            res = "arg"
        else:
            res = "acc"
        lines.append("  " * depth + f"{o} = ({out.ctype})({res});")
        _close(lines, depth)
        self.emit(lines)

    def cat(self, n, val, parts: List[_Ref], dim: int):
        out = self.fresh(n, val)
        nd = len(out.shape)
        dim = dim % nd
        lines: List[str] = []
        off = 0
        for p in parts:
            if len(p.shape) == 1 and p.shape[0] == 0:
                continue
            if p.shape[dim] == 0:
                continue
            body, idx = _loops(p.shape)
            depth = _nloops(body)
            oidx = list(idx)
            oidx[dim] = f"({idx[dim]} + {off})" if off else idx[dim]
            shifted = _Ref(out.base, out.dtype, out.shape, out.stride, out.off)
            body.append("  " * depth + f"{shifted.at(oidx)} = ({out.ctype}){_conv(p.at(idx), p.dtype, out.dtype)};")
            _close(body, depth)
            lines.append("{")
            lines.extend("  " + b for b in body)
            lines.append("}")
            off += p.shape[dim]
        self.emit(lines)

    def stack(self, n, val, parts: List[_Ref], dim: int):
        out = self.fresh(n, val)
        nd = len(out.shape)
        dim = dim % nd
        lines: List[str] = []
        for j, p in enumerate(parts):
            body, idx = _loops(p.shape)
            depth = _nloops(body)
            oidx = list(idx[:dim]) + [str(j)] + list(idx[dim:])
            body.append("  " * depth + f"{out.at(oidx)} = ({out.ctype}){_conv(p.at(idx), p.dtype, out.dtype)};")
            _close(body, depth)
            lines.append("{")
            lines.extend("  " + b for b in body)
            lines.append("}")
        self.emit(lines)

    def index(self, n, val):
        x = self.ref(n.args[0])
        indices = list(n.args[1])
        pos = [i for i, v in enumerate(indices) if v is not None]
        if not pos or pos != list(range(pos[0], pos[-1] + 1)):
            self.fail(n, "advanced indexing with separated index tensors")
        irefs = [self.ref(indices[i]) for i in pos]
        if any(r.dtype not in (torch.int64, torch.int32) for r in irefs):
            self.fail(n, "boolean-mask indexing")
        out = self.fresh(n, val)
        nb = len(out.shape) - (len(x.shape) - len(pos))  # broadcast index dims
        p0 = pos[0]
        bshape = out.shape[p0:p0 + nb]
        lines, idx = _loops(out.shape)
        depth = _nloops(lines)
        bidx = idx[p0:p0 + nb]
        xi = []
        for d in range(len(x.shape)):
            if d < p0:
                xi.append(idx[d])
            elif d in pos:
                v = f"k{d}"
                lines += _checked_index(v, irefs[pos.index(d)].at(bidx, bshape), x.shape[d], depth)
                xi.append(v)
            else:
                xi.append(idx[d - len(pos) + nb])
        lines.append("  " * depth + f"{out.at(idx)} = {x.at(xi)};")
        _close(lines, depth)
        self.emit(lines)

    def gather(self, n, val):
        # out[i] = x[i with dim replaced by index[i]]
        self._take(n, val, lambda ix, idx, dim: ix.at(idx))

    def index_select(self, n, val):
        # out[i] = x[i with dim replaced by index[i_dim]]
        self._take(n, val, lambda ix, idx, dim: ix.at([idx[dim]] if ix.shape else []))

    def _take(self, n, val, index_at):
        """``gather`` / ``index_select`` (``x, dim, index``): along ``dim`` read ``x`` at the index tensor's
        value, ``index_at(index, loop indices, dim)``, bounds-checked."""
        x = self.ref(n.args[0])
        dim = n.args[1] % max(1, len(x.shape))
        ix = self.ref(n.args[2])
        out = self.fresh(n, val)
        lines, idx = _loops(out.shape)
        depth = _nloops(lines)
        lines += _checked_index("g", index_at(ix, idx, dim), x.shape[dim], depth)
        xi = list(idx)
        xi[dim] = "g"
        # the dim read at g even where x has one entry there (:meth:`_Ref.at` skips size-1 dims)
        X = _Ref(x.base, x.dtype, tuple(max(2, s) if d == dim else s for d, s in enumerate(x.shape)), x.stride, x.off)
        lines.append("  " * depth + f"{out.at(idx)} = {X.at(xi)};")
        _close(lines, depth)
        self.emit(lines)

    def eigvalsh(self, n, val):
        """``_linalg_eigh(A, UPLO)`` read for its eigenvalues only: per matrix, a column-major copy and
        LAPACK ``?syevd`` with ``jobz = 'N'`` — what ``torch.linalg.eigvalsh`` runs eagerly (the graph's
        ``compute_v`` is the recording's, made under a dispatch mode; its eigenvectors are unread).  A
        failure to converge sets the error flag 2 (:class:`CKernel` raises ``LinAlgError``)."""
        if any(u.target is not operator.getitem or (u.args[1] != 0 and u.users) for u in n.users):
            self.fail(n, "eigenvectors (only the eigenvalues of eigvalsh are translated)")
        A = self.ref(n.args[0])
        uplo = n.args[1] if len(n.args) > 1 else n.kwargs.get("UPLO", "L")
        if uplo not in ("L", "U"):
            self.fail(n, f"UPLO {uplo!r}")
        w_val = val[0]
        dt = w_val.dtype
        if A.dtype != dt or dt not in (torch.float64, torch.float32):
            self.fail(n, f"eigenvalues of dtype {A.dtype}")
        m = int(A.shape[-1])
        lwork, liwork = syevd_workspace(dt, m)
        self.lapack.add(("syevd", dt))
        w = self.fresh(n, w_val)
        self.refs[n] = [w, None]
        ct = _CTYPES[dt]
        lead = tuple(A.shape[:-2])
        lines, idx = _loops(lead, "b")
        depth = _nloops(lines)
        pad = "  " * depth
        lines += [pad + f"{ct} a[{m * m}], ev[{m}], wk[{lwork}]; int iw[{liwork}];",
                  pad + f"int nn = {m}, lw = {lwork}, liw = {liwork}, info = 0;",
                  pad + f"for (int64_t r = 0; r < {m}; ++r) for (int64_t c = 0; c < {m}; ++c) "
                        f"a[r + c * {m}] = {A.at(list(idx) + ['r', 'c'])};",
                  pad + f'na_syevd_{_SHORT[dt]}("N", "{uplo}", &nn, a, &nn, ev, wk, &lw, iw, &liw, &info);',
                  pad + "if (info != 0) *err = 2;",
                  pad + f"for (int64_t r = 0; r < {m}; ++r) {w.at(list(idx) + ['r'])} = ev[r];"]
        _close(lines, depth)
        self.emit(lines)

    def solve(self, n, val):
        """``_linalg_solve_ex(A, B)`` (``torch.linalg.solve``): per matrix of the broadcast batch, LAPACK
        ``?getrf`` on a column-major copy of ``A`` and ``?getrs`` (``'N'``) on a column-major copy of ``B``
        — what torch runs on the CPU, bit for bit.  Writes the solution, ``LU``, the pivots and ``info``
        (``getrf``'s; a singular ``A`` is caught by the ``_linalg_check_errors`` node that follows)."""
        A_node, B_node = n.args[0], n.args[1]
        left = n.args[2] if len(n.args) > 2 else n.kwargs.get("left", True)
        if not left:
            self.fail(n, "left=False")
        A, Bv = self.ref(A_node), self.ref(B_node)
        x_val, lu_val, piv_val, info_val = val
        dt = x_val.dtype
        if A.dtype != dt or Bv.dtype != dt or dt not in (torch.float64, torch.float32):
            self.fail(n, f"a solve in dtype {A.dtype}/{Bv.dtype}")
        m = int(A.shape[-1])
        vector = tuple(x_val.shape) == tuple(lu_val.shape[:-1])
        k = 1 if vector else int(x_val.shape[-1])
        outs = [self.fresh(n, v) for v in val]
        self.refs[n] = outs
        X, LU, PIV, INFO = outs
        self.lapack.update({("getrf", dt), ("getrs", dt)})
        ct = _CTYPES[dt]
        batch = tuple(x_val.shape[:-1] if vector else x_val.shape[:-2])  # A's and B's batches broadcast
        lines, idx = _loops(batch, "b")
        depth = _nloops(lines)
        pad = "  " * depth
        bi = list(idx)
        mat = batch + (m, m)
        rhs = batch + ((m,) if vector else (m, k))

        def at_rhs(ref, r, j):
            return ref.at(bi + [r] if vector else bi + [r, j], rhs)

        sfx = _SHORT[dt]
        lines += [pad + f"{ct} a[{m * m}], bx[{m * k}]; int ip[{m}]; int nn = {m}, nr = {k}, info = 0, info2 = 0;",
                  pad + f"for (int64_t r = 0; r < {m}; ++r) for (int64_t c = 0; c < {m}; ++c) "
                        f"a[r + c * {m}] = {A.at(bi + ['r', 'c'], mat)};",
                  pad + f"for (int64_t r = 0; r < {m}; ++r) for (int64_t j = 0; j < {k}; ++j) "
                        f"bx[r + j * {m}] = {at_rhs(Bv, 'r', 'j')};",
                  pad + f"na_getrf_{sfx}(&nn, &nn, a, &nn, ip, &info);",
                  pad + f'na_getrs_{sfx}("N", &nn, &nr, a, &nn, ip, bx, &nn, &info2);',
                  pad + f"for (int64_t r = 0; r < {m}; ++r) for (int64_t j = 0; j < {k}; ++j) "
                        f"{at_rhs(X, 'r', 'j')} = bx[r + j * {m}];",
                  pad + f"for (int64_t r = 0; r < {m}; ++r) for (int64_t c = 0; c < {m}; ++c) "
                        f"{LU.at(bi + ['r', 'c'], mat)} = a[r + c * {m}];",
                  pad + f"for (int64_t r = 0; r < {m}; ++r) {PIV.at(bi + ['r'], batch + (m,))} = ip[r];",
                  pad + f"{INFO.at(bi, batch)} = info;"]
        _close(lines, depth)
        self.emit(lines)

    def det(self, n, val):
        """``_linalg_det(A)`` (``torch.linalg.det``) as torch computes it on the CPU: LAPACK ``?getrf`` of
        ``A`` — of ``Aᵀ``, i.e. ``A``'s own row-major elements, where ``A`` is contiguous — then the sign of
        the pivots' permutation times the product of ``LU``'s diagonal in index order."""
        A = self.ref(n.args[0])
        d_val, lu_val, piv_val = val
        dt = d_val.dtype
        if A.dtype != dt or dt not in (torch.float64, torch.float32):
            self.fail(n, f"a determinant in dtype {A.dtype}")
        transposed = self._meta(n.args[0]).is_contiguous()
        m = int(A.shape[-1])
        D, LU, PIV = (self.fresh(n, v) for v in val)
        self.refs[n] = [D, LU, PIV]
        self.lapack.add(("getrf", dt))
        ct = _CTYPES[dt]
        batch = tuple(A.shape[:-2])
        lines, idx = _loops(batch, "b")
        depth = _nloops(lines)
        pad = "  " * depth
        bi = list(idx)
        place = f"r * {m} + c" if transposed else f"r + c * {m}"
        lines += [pad + f"{ct} a[{m * m}]; int ip[{m}]; int nn = {m}, info = 0; int64_t odd = 0; {ct} p = 1;",
                  pad + f"for (int64_t r = 0; r < {m}; ++r) for (int64_t c = 0; c < {m}; ++c) "
                        f"a[{place}] = {A.at(bi + ['r', 'c'])};",
                  pad + f"na_getrf_{_SHORT[dt]}(&nn, &nn, a, &nn, ip, &info);",
                  pad + f"for (int64_t r = 0; r < {m}; ++r) {{ p = p * a[r + r * {m}]; odd += ip[r] != r + 1; }}",
                  pad + f"{D.at(bi)} = ({ct})(1 - 2 * (odd % 2)) * p;",
                  pad + f"for (int64_t r = 0; r < {m}; ++r) for (int64_t c = 0; c < {m}; ++c) "
                        f"{LU.at(bi + ['r', 'c'])} = a[r + c * {m}];",
                  pad + f"for (int64_t r = 0; r < {m}; ++r) {PIV.at(bi + ['r'])} = ip[r];"]
        _close(lines, depth)
        self.emit(lines)

    def minmax_dim(self, n, val):
        """``min(x, dim)`` / ``max(x, dim)`` with indices: along ``dim`` in index order, the first extreme
        value and its index; the first NaN wins (value and index), as torch's CPU kernel has it."""
        x = self.ref(n.args[0])
        nd = len(x.shape)
        dim = n.args[1] % max(1, nd)
        keep = n.args[2] if len(n.args) > 2 else n.kwargs.get("keepdim", False)
        size = int(x.shape[dim]) if nd else 1
        if size == 0:
            self.fail(n, "a reduction over an empty dim")
        V, I = self.fresh(n, val[0]), self.fresh(n, val[1])
        self.refs[n] = [V, I]
        ct = x.ctype
        op = "<" if n.target is _aten.min.dim else ">"
        lines, idx = _loops(V.shape)
        depth = _nloops(lines)
        pad = "  " * depth
        nan = x.dtype.is_floating_point
        # the reduced dim read at r even where x has one entry there (:meth:`_Ref.at` skips size-1 dims)
        X = _Ref(x.base, x.dtype, tuple(max(2, s_) if d == dim else s_ for d, s_ in enumerate(x.shape)), x.stride, x.off)

        def at(r):
            return X.at(idx[:dim] + [r] + idx[dim + (1 if keep else 0):]) if nd else x.at([])

        lines += [pad + f"{ct} acc = {at('0')}; int64_t arg = 0;",
                  pad + (f"if (!isnan(acc)) " if nan else "") + f"for (int64_t r = 1; r < {size}; ++r) {{",
                  pad + f"  {ct} v = {at('r')};",
                  *([pad + "  if (isnan(v)) { acc = v; arg = r; break; }"] if nan else []),
                  pad + f"  if (v {op} acc) {{ acc = v; arg = r; }}",
                  pad + "}",
                  pad + f"{V.at(idx)} = acc;",
                  pad + f"{I.at(idx)} = arg;"]
        _close(lines, depth)
        self.emit(lines)

    def check_errors(self, n):
        """``_linalg_check_errors(info, api, is_matrix)``: a nonzero ``info`` sets the error flag 3
        (:class:`CKernel` raises ``LinAlgError``, as torch does eagerly)."""
        info = self.ref(n.args[0])
        lines, idx = _loops(info.shape)
        depth = _nloops(lines)
        lines.append("  " * depth + f"if ({info.at(idx)} != 0) *err = 3;")
        _close(lines, depth)
        self.refs[n] = None
        self.emit(lines)

    def view_backward(self, n, val):
        """``select_backward(g, sizes, dim, index)`` / ``slice_backward(g, sizes, dim, start, end, step)``
        (autograd inside a block's step): zeros of ``sizes`` with ``g`` where the view took its elements."""
        g = self.ref(n.args[0])
        sizes = list(n.args[1])
        dim = n.args[2] % len(sizes)
        size = sizes[dim]
        out = self.fresh(n, val)
        ct = out.ctype
        if n.target is _aten.select_backward.default:
            index = n.args[3] % size

            def expr(idx):
                gi = [v for d, v in enumerate(idx) if d != dim]
                return f"({idx[dim]} == {index} ? {g.at(gi)} : ({ct})0)"
        else:
            start, end, step = n.args[3:6]
            start = start + size if start < 0 else start
            end = end + size if end < 0 else end
            start, end = min(max(start, 0), size), min(max(end, 0), size)

            def expr(idx):
                i = idx[dim]
                gi = list(idx)
                gi[dim] = f"(({i} - {start}) / {step})"
                return (f"(({i} >= {start} && {i} < {end} && ({i} - {start}) % {step} == 0) ? "
                        f"{g.at(gi)} : ({ct})0)")
        return self.elementwise(out, expr)

    def arange(self, n, val):
        t = n.target
        a = n.args
        if t is _aten.arange.default:
            start, step = 0, 1
        elif t is _aten.arange.start:
            start, step = a[0], 1
        else:
            start, step = a[0], (a[2] if len(a) > 2 else 1)
        out = self.fresh(n, val)
        dt = val.dtype
        self.elementwise(out, lambda idx: f"({_literal(start, dt)} + ({_CTYPES[dt]}){idx[0]} * {_literal(step, dt)})")

    def matmul(self, n, val):
        t = n.target
        out = self.fresh(n, val)
        ct = out.ctype
        if t is _aten.addmm.default:
            c, a, b = (self.ref(x) for x in n.args[:3])
            beta, alpha = n.kwargs.get("beta", 1), n.kwargs.get("alpha", 1)
        else:
            a, b = self.ref(n.args[0]), self.ref(n.args[1])
            c = None
        lines, idx = _loops(out.shape)
        depth = _nloops(lines)
        if t is _aten.mv.default:
            K = a.shape[1]
            ai, bi = [idx[0], "q"], ["q"]
        elif t is _aten.bmm.default:
            K = a.shape[2]
            ai, bi = [idx[0], idx[1], "q"], [idx[0], "q", idx[2]]
        else:
            K = a.shape[1]
            ai, bi = [idx[0], "q"], ["q", idx[1]]
        A = _Ref(a.base, a.dtype, a.shape, a.stride, a.off)
        Bm = _Ref(b.base, b.dtype, b.shape, b.stride, b.off)
        lines.append("  " * depth + f"{ct} acc = 0;")
        lines.append("  " * depth + f"for (int64_t q = 0; q < {K}; ++q) acc = acc + ({ct}){A.at(ai)} * ({ct}){Bm.at(bi)};")
        if c is not None:
            expr = "acc"
            if alpha != 1:
                expr = f"{_literal(alpha, val.dtype)} * acc"
            cv = _val(c, idx, out.shape, ct, val.dtype)
            if beta != 1:
                cv = f"{_literal(beta, val.dtype)} * {cv}"
            lines.append("  " * depth + f"{out.at(idx)} = {cv} + {expr};")
        else:
            lines.append("  " * depth + f"{out.at(idx)} = acc;")
        _close(lines, depth)
        self.emit(lines)

    def reshape_copy(self, n, val):
        x = self.ref(n.args[0])
        out = self.fresh(n, val)
        lines, idx = _loops(out.shape)
        depth = _nloops(lines)
        # row-major linear position in the output, unravelled over the input's shape
        lin = " + ".join([f"{i}*{int(math.prod(out.shape[d + 1:]))}" for d, i in enumerate(idx)]) or "0"
        lines.append("  " * depth + f"int64_t lin = {lin};")
        xi = []
        for d in range(len(x.shape)):
            inner = int(math.prod(x.shape[d + 1:]))
            xi.append(f"((lin / {inner}) % {x.shape[d]})")
        X = _Ref(x.base, x.dtype, tuple(max(2, s) if s == 1 else s for s in x.shape), x.stride, x.off)
        lines.append("  " * depth + f"{out.at(idx)} = {X.at(xi)};")
        _close(lines, depth)
        self.emit(lines)

    # ---------------------------------------------------------------- carried pools written in place
    # A carried pool is the ``cat`` of its entries' new values; most of them are the record slots, each a
    # ``where(this slot is recorded now, new value, old slots)`` over all of the chunk's record slots.
    # Computed as they stand, each step would write every slot three times (the ``where``, the ``cat``,
    # the staging copy) and copy the pool back.  Instead, where the ``cat``'s parts read nothing of the
    # pool's input but their own place in it, the pool is written in place after every other node has
    # run: a part that is its own old value is skipped, a ``where`` over its old value writes only where
    # its condition holds, any other part is copied to its place.
    def _plan_in_place(self, nodes, outs, out_idx: int) -> None:
        """Candidates (checked as their nodes come, :meth:`_defer_where`, :meth:`_defer_cat`): a pool output
        that is a 1-D ``cat`` read by nothing else, and its parts that are a view of a ``where`` read by
        nothing else.  Their operands live to the end of the step."""
        self.cat_cand: Dict[torch.fx.Node, int] = {}
        self.where_cand: Dict[torch.fx.Node, Tuple[torch.fx.Node, torch.fx.Node, int]] = {}
        self.view_cand: Dict[torch.fx.Node, torch.fx.Node] = {}
        self.where_ok: Dict[torch.fx.Node, Tuple[int, int]] = {}
        self.cat_ok: Dict[torch.fx.Node, Tuple[int, list]] = {}
        carried = outs[1:]
        self.carried_bases = {f"in{j}" for j in range(len(carried))}
        self.where_spans: Dict[str, List[Tuple[int, int]]] = {}  # pool input -> candidate where places
        for j, o in enumerate(carried):
            if not (isinstance(o, torch.fx.Node) and o.target is _aten.cat.default and len(o.users) == 1
                    and carried.count(o) == 1 and self._meta(o).ndim == 1):
                continue
            parts = list(o.args[0])
            self.cat_cand[o] = j
            off = 0
            for p in parts:
                if not isinstance(p, torch.fx.Node):
                    break
                self.last_use[p] = out_idx
                W = p.args[0] if p.target in _VIEWS and p.args else None
                if (isinstance(W, torch.fx.Node) and W.target is _aten.where.self and len(W.users) == 1
                        and len(p.users) == 1 and parts.count(p) == 1):
                    self.where_cand[W] = (p, o, off)
                    self.view_cand[p] = W
                    self.where_spans.setdefault(f"in{j}", []).append((off, off + int(self._meta(p).numel())))
                    for a in W.args[:2]:
                        if isinstance(a, torch.fx.Node):
                            self.last_use[a] = out_idx
                off += int(self._meta(p).numel())

    def _defer_where(self, W) -> bool:
        """Whether ``where(c, a, b)`` can be written into its pool in place: ``b`` is the pool input's own
        elements at the place the ``where`` takes in the pool, contiguous."""
        p, cat, off = self.where_cand[W]
        j = self.cat_cand[cat]
        b = self.refs.get(W.args[2]) if isinstance(W.args[2], torch.fx.Node) else None
        v = self._meta(W)
        if not (isinstance(b, _Ref) and b.base == f"in{j}" and b.off == off and tuple(b.shape) == tuple(v.shape)
                and tuple(b.stride) == tuple(_contig(v.shape)) and isinstance(self.refs.get(W.args[0]), _Ref)
                and isinstance(self.refs.get(W.args[1]), _Ref) and v.dtype in _CTYPES
                and tuple(self._meta(p).shape) == (v.numel(),)):
            return False
        # its operands are read when the writes are made, after the step: none may read a place of a pool
        # that another such where writes (the ``where`` writes come first, then the other parts)
        for r in (self.refs[W.args[0]], self.refs[W.args[1]]):
            if r.base in self.carried_bases:
                lo = r.off
                hi = r.off + 1 + sum((sz - 1) * st for sz, st in zip(r.shape, r.stride) if sz > 0)
                if any(lo < b and a < hi for a, b in self.where_spans.get(r.base, [])):
                    return False
        self.where_ok[W] = (j, off)
        return True

    def _defer_cat(self, cat) -> bool:
        """Whether pool output ``cat`` is written in place: no part reads its pool's input elsewhere than at
        its own place.  If not, the parts deferred so far are computed here and the ``cat`` as usual."""
        j = self.cat_cand[cat]
        items, off, ok = [], 0, True
        for p in cat.args[0]:
            size = int(self._meta(p).numel())
            if size == 0:
                continue
            if self.view_cand.get(p) in self.where_ok:
                items.append(("where", self.view_cand[p], off))
            else:
                r = self.ref(p)
                if r.base == f"in{j}" and r.off == off and (size <= 1 or tuple(r.stride) == (1,)) and len(r.shape) <= 1:
                    items.append(("same", p, off))
                elif r.base in self.carried_bases:
                    ok = False  # it reads a pool that may be written in place before it is copied
                else:
                    items.append(("copy", p, off))
            off += size
        if ok:
            self.cat_ok[cat] = (j, items)
            return True
        for p in cat.args[0]:  # computed as they stand, now (their operands are live to the end)
            W = self.view_cand.get(p)
            if W in self.where_ok:
                del self.where_ok[W]
                self.node(W, -1)
                self.node(p, -1)
        return False

    def _in_place_writes(self, cat, kinds) -> None:
        j, items = self.cat_ok[cat]
        dt = self._meta(cat).dtype
        ct = _CTYPES[dt]
        for kind, x, off in items:
            if kind not in kinds:
                continue
            if kind == "copy":
                r = self.ref(x)
                if int(math.prod(r.shape)) == 0:
                    continue
                flat = _Ref(f"in{j}", dt, tuple(r.shape), tuple(_contig(r.shape)), off)
                self.elementwise(flat, lambda idx: _conv(r.at(idx), r.dtype, dt))
                continue
            W = x
            v = self._meta(W)
            shape = tuple(v.shape)
            c, a = self.ref(W.args[0]), self.ref(W.args[1])
            dst = _Ref(f"in{j}", dt, shape, tuple(_contig(shape)), off)
            wct = _CTYPES[v.dtype]
            lines, idx = _loops(shape)
            depth = _nloops(lines)
            # a condition that varies along the first dim only (the record slot) is tested once per slot
            lead = len(shape) - len(c.shape)
            slot_only = len(shape) >= 1 and shape[0] > 1 and all(
                c.shape[d - lead] == 1 for d in range(max(1, lead), len(shape)))
            test = f"{_val(c, list(idx[:1]) + ['0'] * (len(shape) - 1), shape, 'uint8_t', torch.bool)}"
            body = f"{dst.at(idx)} = ({ct}){_conv(_val(a, idx, shape, wct, v.dtype), v.dtype, dt)};"
            if slot_only:
                lines.insert(1, "  " + f"if (!{test}) continue;")
                lines.append("  " * depth + body)
            else:
                cond = _val(c, idx, shape, "uint8_t", torch.bool)
                lines.append("  " * depth + f"if ({cond}) {body}")
            _close(lines, depth)
            self.emit(lines)

    # ---------------------------------------------------------------- driver
    def run(self, n_lead: int) -> Tuple[str, Dict[torch.dtype, int], List[Tuple[str, torch.dtype, int]]]:
        g = self.gm.graph
        nodes = list(g.nodes)
        for i, n in enumerate(nodes):
            for a in n.all_input_nodes:
                self.last_use[a] = i
        out_node = next(n for n in nodes if n.op == "output")
        outs = list(out_node.args[0])
        phs = [n for n in nodes if n.op == "placeholder"]
        for j, p in enumerate(phs):
            v = self._meta(p)
            if v.dtype not in _CTYPES:
                raise UnsupportedOp(f"input {p.name} of dtype {v.dtype}")
            if j < 2:
                self.refs[p] = _Ref(f"K{j}", v.dtype, tuple(v.shape), tuple(v.stride()), 0)
            else:
                # the pointer passed is the tensor's first element (data_ptr), not its storage's
                self.refs[p] = _Ref(f"in{j - 2}", v.dtype, tuple(v.shape), tuple(v.stride()), 0)
            self.storage_of[p] = p
        self._plan_in_place(nodes, outs, nodes.index(out_node))
        # storage liveness: a storage lives until the last use of any node that views it
        live_until: Dict[torch.fx.Node, int] = {}
        for i, n in enumerate(nodes):
            if n.op in ("placeholder", "output"):
                continue
            if not supported(n.target):
                self.fail(n, "operation not translated to C")
            if n in self.where_cand and self._defer_where(n):
                pass  # written into its pool after the step (:meth:`_in_place_writes`)
            elif n in self.view_cand and self.view_cand[n] in self.where_ok:
                pass
            elif n in self.cat_cand and self._defer_cat(n):
                pass
            else:
                self.node(n, i)
            root = self.storage_of.get(n)
            if root is not None:
                live_until[root] = max(live_until.get(root, i), self.last_use.get(n, i))
            for a in n.all_input_nodes:
                r = self.storage_of.get(a)
                if r is not None:
                    live_until[r] = max(live_until.get(r, i), self.last_use.get(a, i))
            # free storages whose every viewer has been read for the last time
            # (the carried outputs' storages live to the end: their last reader is the output node)
            for root, end in list(live_until.items()):
                if end <= i and root in self.owned:
                    dt, off, sz = self.owned.pop(root)
                    self.ws.release(dt, off, sz)
                    del live_until[root]
        # the carried outputs: staged (fresh contiguous) so that no output aliases another or an input;
        # a pool written in place (its parts read nothing of it but themselves) is written after them
        stage = []
        out_refs = []
        for j, o in enumerate(outs[1:]):
            if o in self.cat_ok:
                continue
            r = self.ref(o)
            size = int(math.prod(r.shape)) if r.shape else 1
            off = self.ws.alloc(r.dtype, size)
            st = _Ref(f"w_{_SHORT[r.dtype]}", r.dtype, r.shape, tuple(_contig(r.shape)), off)
            stage.append((r, st))
            out_refs.append((f"in{j}", r.dtype, size))
        for r, st in stage:
            lines, idx = _loops(r.shape)
            depth = _nloops(lines)
            lines.append("  " * depth + f"{st.at(idx)} = {r.at(idx)};")
            _close(lines, depth)
            self.emit(lines)
        for kinds in (("where",), ("copy",)):  # every where first: their operands may read the pools
            for o in outs[1:]:
                if o in self.cat_ok:
                    self._in_place_writes(o, kinds)
        copies = []
        for (name, dt, size), (_, st) in zip(out_refs, stage):
            copies.append(f"  memcpy({name}, {st.base} + {st.off}, sizeof({_CTYPES[dt]}) * {size});")
        # the k+1 output is the driver's own increment
        k_out = outs[0]
        if not (isinstance(k_out, torch.fx.Node)):
            raise UnsupportedOp("the step's first output is not k + 1")
        sizes = dict(self.ws.top)
        return self.lines, sizes, copies


def _conv(x: str, src: torch.dtype, dst: torch.dtype) -> str:
    """C expression ``x`` of dtype ``src`` converted as torch converts to ``dst`` (to bool: ``!= 0``)."""
    if dst == torch.bool and src != torch.bool:
        return f"({x} != 0)"
    return x


def _contig(shape) -> List[int]:
    st, acc = [], 1
    for s in reversed(shape):
        st.append(acc)
        acc *= max(1, s)
    return list(reversed(st))


def _example(a: Tensor) -> Tensor:
    """A copy of input ``a`` in a storage of its own, with ``a``'s shape, strides and storage offset."""
    base = torch.empty(int(a.storage_offset()) + max(1, _extent(a)), dtype=a.dtype, device=a.device)
    m = base.as_strided(tuple(a.shape), tuple(a.stride()), int(a.storage_offset()))
    m.copy_(a)
    return m


def propagate_meta(gm: torch.fx.GraphModule, args: Sequence[Tensor]) -> None:
    """Set ``node.meta["val"]`` of every node of ``gm`` to its value for inputs ``args`` (shape, strides,
    storage offset, aliasing) — what the translation reads.

    The graph is run once on copies of ``args`` by the CPU kernels themselves: the strides are those the
    recording (:func:`~neuroadapt.sim.engine.tracer.record`) saw, so every view it recorded is valid for
    them, and no Python meta kernel runs (their first call imports dynamo, about two seconds).  The
    random-number state is restored afterwards."""
    env: Dict[torch.fx.Node, object] = {}
    phs = [n for n in gm.graph.nodes if n.op == "placeholder"]
    for n, a in zip(phs, args):
        env[n] = _example(a)
        n.meta["val"] = env[n]

    def load(a):
        return env[a]

    with torch.random.fork_rng(devices=[]):
        for n in gm.graph.nodes:
            if n.op != "call_function":
                continue
            v = n.target(*torch.fx.node.map_arg(n.args, load), **torch.fx.node.map_arg(n.kwargs, load))
            env[n] = v
            n.meta["val"] = v


def generate(gm: torch.fx.GraphModule, args: Sequence[Tensor], n_carry: int) -> Tuple[str, Dict[torch.dtype, int]]:
    """C source of the chunk driver ``na_run(k0, k1, inputs, workspaces, err)`` for traced step ``gm``.

    ``gm(k, k0, *carry, *consts) -> (k + 1, *carry)`` is the step of :class:`CompiledChunk`; ``args``
    are example values of its inputs (``k``, ``k0``, then the carry and constant pools), used for the
    shapes and strides of every node (:func:`propagate_meta`).  Returns the source and the workspace
    elements it needs per dtype.
    """
    with torch.no_grad():
        propagate_meta(gm, args)
    g = _Gen(gm)
    body, sizes, copies = g.run(2)
    phs = [n for n in gm.graph.nodes if n.op == "placeholder"]
    decl = []
    for j, p in enumerate(phs[2:]):
        v = p.meta["val"]
        decl.append(f"  {_CTYPES[v.dtype]}* in{j} = ({_CTYPES[v.dtype]}*)inputs[{j}];")
    ws = []
    for i, (dt, n) in enumerate(sorted(sizes.items(), key=lambda kv: _SHORT[kv[0]])):
        ws.append(f"  {_CTYPES[dt]}* w_{_SHORT[dt]} = ({_CTYPES[dt]}*)work[{i}];")
    k_dt = _CTYPES[phs[0].meta["val"].dtype]
    # the step in parts of PART_BLOCKS node blocks, each a function of its own: the compiler's time grows
    # faster than the size of one function (a 2-member step in one function: 3.7 s to build; in parts: 1 s)
    parts, calls = [], []
    for i in range(0, len(body), PART_BLOCKS):
        name = f"na_part_{i // PART_BLOCKS}"
        parts += [f"static void {name}(void** inputs, void** work, {k_dt}* K0, {k_dt}* K1, int64_t* err) {{",
                  *decl, *ws, *(ln for blk in body[i:i + PART_BLOCKS] for ln in blk), "}", ""]
        calls.append(f"    {name}(inputs, work, K0, K1, err);")
    src = [_PRELUDE, *_lapack_decls(g.lapack),
           f"/* neuroadapt C kernel v{CKERNEL_VERSION}: {len(list(gm.graph.nodes))} graph nodes, "
           f"{n_carry} carried pools */",
           *parts,
           "int64_t na_run(int64_t k_start, int64_t k_stop, void** inputs, void** work, int64_t* err) {",
           *decl, *ws,
           f"  {k_dt} K0[1]; {k_dt} K1[1];",
           "  K1[0] = k_start;",
           "  for (int64_t k = k_start; k < k_stop; ++k) {",
           "  K0[0] = k;",
           *calls,
           *copies,
           "  if (*err) return k;",
           "  }",
           "  return k_stop;",
           "}"]
    return "\n".join(src), {dt: n for dt, n in sizes.items()}


def _lapack_decls(used) -> List[str]:
    """The LAPACK routines ``used`` (``{(routine, dtype)}``) as pointers set by ``na_set_lapack(fns)`` (fns
    in the order of :data:`_LAPACK`) when the library is loaded; nothing for a kernel that calls none."""
    if not used:
        return []
    ptrs = lapack_pointers()
    lines, sets = [], []
    for i, ((routine, dt), p) in enumerate(zip(_LAPACK, ptrs)):
        if (routine, dt) not in used:
            continue
        if not p:
            raise UnsupportedOp(f"LAPACK: torch's CPU library does not export {_symbol(routine, dt)}")
        name = f"na_{routine}_{_SHORT[dt]}"
        lines.append(f"typedef void (*{name}_t)({_LAPACK_SIG[routine].format(t=_CTYPES[dt])});")
        lines.append(f"static {name}_t {name} = 0;")
        sets.append(f"  {name} = ({name}_t)fns[{i}];")
    return [*lines, "void na_set_lapack(void** fns) {", *sets, "}"]


# ============================================================================ build and run
def build(source: str, path: str, cc: Optional[str] = None, opt: str = OPT_LARGE) -> str:
    """Compile ``source`` into the shared library ``path`` (written under a temporary name and moved
    into place, so a library in use is never overwritten); returns ``path``.  Raises ``RuntimeError``
    with the compiler's first error line."""
    cc = cc or compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set CC, or install cc, gcc or clang)")
    d = os.path.dirname(path) or "."
    os.makedirs(d, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=d) as tmp:
        c_file = os.path.join(tmp, "kernel.c")
        with open(c_file, "w", encoding="ascii") as fh:
            fh.write(source)
        so = os.path.join(tmp, "kernel.so")
        proc = subprocess.run(cc.split() + [opt, *CFLAGS, "-o", so, c_file, "-lm"], capture_output=True, text=True)
        if proc.returncode != 0:
            first = next((ln for ln in proc.stderr.splitlines() if "error" in ln), proc.stderr.strip()[:300])
            raise RuntimeError(f"C kernel build failed: {first}")
        os.replace(so, path)
    return path


def source_key(source: str, cc: Optional[str] = None, opt: str = OPT_LARGE) -> str:
    """The cache key of a library: the source, the flags and the compiler."""
    h = hashlib.sha256()
    for part in (CKERNEL_VERSION, source, opt, " ".join(CFLAGS), cc or compiler() or ""):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


class CKernel:
    """A built C kernel: ``kernel(k0, k1, carry_pools, const_pools) -> carry_pools`` (new tensors).

    Parameters
    ----------
    path : str
        The shared library (:func:`build`).
    work : dict of dtype to int
        Workspace elements per dtype (:func:`generate`).
    """

    def __init__(self, path: str, work: Dict[torch.dtype, int]):
        self.lib = ctypes.CDLL(path)
        self.fn = self.lib.na_run
        self.fn.restype = ctypes.c_int64
        self.fn.argtypes = [ctypes.c_int64, ctypes.c_int64, ctypes.POINTER(ctypes.c_void_p),
                            ctypes.POINTER(ctypes.c_void_p), ctypes.POINTER(ctypes.c_int64)]
        order = sorted(work.items(), key=lambda kv: _SHORT[kv[0]])
        self.work = [torch.zeros(max(1, n), dtype=dt) for dt, n in order]
        self._wptr = (ctypes.c_void_p * max(1, len(self.work)))(*[w.data_ptr() for w in self.work])
        self._err = ctypes.c_int64(0)
        if hasattr(self.lib, "na_set_lapack"):
            fns = lapack_pointers()
            self._fns = (ctypes.c_void_p * len(fns))(*fns)
            self.lib.na_set_lapack(self._fns)

    def __call__(self, k0: int, k1: int, carry: Sequence[Tensor], consts: Sequence[Tensor]) -> List[Tensor]:
        out = [c.contiguous().clone() for c in carry]
        ins = out + [c.contiguous() for c in consts]
        ptrs = (ctypes.c_void_p * max(1, len(ins)))(*[t.data_ptr() for t in ins])
        self._err.value = 0
        reached = self.fn(int(k0), int(k1), ptrs, self._wptr, ctypes.byref(self._err))
        if self._err.value == 2:
            raise torch.linalg.LinAlgError(f"linalg.eigh: the algorithm failed to converge (C kernel, step {reached})")
        if self._err.value == 3:
            raise torch.linalg.LinAlgError(f"torch.linalg.solve: the input matrix is singular (C kernel, step {reached})")
        if self._err.value:
            raise IndexError(f"C kernel: an index out of range at step {reached}")
        return out


# ============================================================================ the chunk
#: Kernels loaded in this process: graph key -> (library path, workspace sizes).
_BUILT: Dict[str, Tuple[str, Dict[torch.dtype, int]]] = {}


def _entry_path(key: str) -> str:
    from .compiled import cache_dir

    return os.path.join(cache_dir(), f"ckernel-{key}.json")


def _read_entry(key: str) -> Optional[Tuple[str, Dict[torch.dtype, int]]]:
    """``(library, workspace)`` of the kernel built for traced graph ``key`` in the disk cache, or ``None``."""
    import json

    try:
        with open(_entry_path(key), encoding="utf-8") as fh:
            e = json.load(fh)
        so = os.path.join(os.path.dirname(_entry_path(key)), e["library"])
        work = {getattr(torch, name): int(n) for name, n in e["work"].items()}
    except (OSError, ValueError, KeyError, AttributeError, TypeError):
        return None
    return (so, work) if os.path.exists(so) else None


def has_kernel(key: Optional[str]) -> bool:
    """Whether a C kernel is built for the traced graph of key ``key``."""
    return key is not None and (key in _BUILT or _read_entry(key) is not None)


class CKernelChunk:
    """The C kernel of a traced :class:`~neuroadapt.sim.engine.CompiledChunk`, called like it:
    ``chunk(k0, k1, carry) -> carry`` (steps ``k0 .. k1 - 1``; the carry's entries are views of the
    output pools, a :class:`~neuroadapt.sim.engine.PoolCarry`).

    Parameters
    ----------
    chunk : CompiledChunk
        Traced (or keyed from the fingerprint index when its kernel is built).
    carry : dict of str to Tensor
        Example carry (shapes of the pools).

    Attributes
    ----------
    cached : {"memory", "disk", None}
        Where the library came from (``None``: generated and built in this run).
    build_s : float
        Seconds of generation and build (or of the lookup).
    """

    def __init__(self, chunk, carry: Dict[str, Tensor]):
        if carry["y"].device.type != "cpu":
            raise UnsupportedOp(f"the C kernel runs on the CPU, not on {carry['y'].device}")
        tic = _time.perf_counter()
        self.chunk = chunk
        self.packer = chunk.packer
        self.consts = [c.contiguous() for c in chunk.consts]
        key = chunk.key
        found, self.cached = (_BUILT[key], "memory") if key in _BUILT else (None, None)
        if found is None and key is not None:
            found = _read_entry(key)
            self.cached = "disk" if found is not None else None
        if found is None:
            if chunk.gm is None:
                chunk.trace()
                key = chunk.key
            found = self._build(key, carry)
        _BUILT[key] = found
        self.path, self.work = found
        self.kernel = CKernel(self.path, self.work)
        self.build_s = _time.perf_counter() - tic
        self.n_calls = 0

    def _build(self, key: str, carry) -> Tuple[str, Dict[torch.dtype, int]]:
        import json

        from .compiled import cache_dir

        k = torch.zeros((), dtype=torch.long)
        args = (k, k.clone(), *self.packer.pack(carry), *self.consts)
        src, work = generate(self.chunk.gm, args, len(self.packer.dtypes))
        opt = OPT_SMALL if int(carry["y"].shape[0]) <= SMALL_MEMBERS else OPT_LARGE
        skey = source_key(src, opt=opt)
        so = os.path.join(cache_dir(), f"ckernel-{skey}.so")
        if not os.path.exists(so):
            build(src, so, opt=opt)
        entry = {"library": os.path.basename(so), "work": {str(dt).split(".")[1]: n for dt, n in work.items()}}
        try:
            tmp = f"{_entry_path(key)}.{os.getpid()}.tmp"
            with open(tmp, "w", encoding="utf-8") as fh:
                json.dump(entry, fh)
            os.replace(tmp, _entry_path(key))
        except OSError:  # a read-only cache: built again next time, nothing else changes
            pass
        return so, work

    def __call__(self, k0: int, k1: int, carry: Dict[str, Tensor]) -> Dict[str, Tensor]:
        from .carry import PoolCarry

        pools = carry.pools_for(self) if isinstance(carry, PoolCarry) else None
        if pools is None:
            pools = self.packer.pack(carry)
        with torch.no_grad():
            out = self.kernel(k0, k1, pools, self.consts)
        self.n_calls += 1
        return PoolCarry(self.packer.views(out), out, self)

    def close(self) -> None:
        """Nothing to release (the runner protocol)."""
