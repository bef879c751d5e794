"""Engines behind one interface: the loop asks a runner to advance the carry, nothing more.

A runner is chosen before the stepping loop starts (:func:`make_runner`) and has one method,
:meth:`Runner.advance` ``(k, k1, carry) -> (carry, k_reached, step_s)``: advance the
:class:`~neuroadapt.sim.engine.Carry` from step ``k``
towards ``k1`` and say how far it got and how many seconds of steady-state stepping that took
(``None`` for a call that compiled: the compiled runner's first call compiles and advances one step,
so its time is the compile time).

* :class:`EagerRunner` — the step program called once per step from Python;
* :class:`AutoRunner` — ``compile="auto"``: eager at once; then the C kernel (seconds to build), and
  for large batches the AOTInductor package compiled in another process meanwhile, switched to when
  ready;
* :class:`CKernelRunner` — ``compile="c"``: the step traced once and run as a C kernel
  (:mod:`neuroadapt.sim.engine.ckernel`), falling back to the eager runner where it cannot be built;
* :class:`CompiledRunner` — the step traced once and run in chunks inside one AOTInductor loop
  (:func:`neuroadapt.sim.engine.compiled_runner`).  Where compilation is unavailable or fails it
  falls back to the eager runner itself, with one warning naming the reason; the loop never sees
  the difference (both give the same result to rounding).
"""
from __future__ import annotations

import time
from typing import Optional, Tuple

import torch

from .engine import Carry, compiled_runner, warn_once


class Runner:
    """Advances a :class:`~neuroadapt.sim.engine.StepProgram`'s carry (module docstring)."""

    #: ``"eager"`` or ``"compiled"``: what actually runs
    engine: str = "eager"
    #: why the eager engine runs where the compiled one was asked for (``None`` otherwise)
    fallback: Optional[str] = None
    #: seconds of tracing and compilation
    compile_s: float = 0.0

    def advance(self, k: int, k1: int, carry: Carry) -> Tuple[Carry, int, Optional[float]]:
        raise NotImplementedError

    def info(self) -> dict:
        """What ``SimResult.info`` records of the engine."""
        return {"engine": self.engine, "compile_s": self.compile_s, "fallback": self.fallback}

    def close(self) -> None:
        """Release what the runner holds (compiled packages, threads)."""


class EagerRunner(Runner):
    """The step program called step by step."""

    def __init__(self, prog, reason: Optional[str] = None):
        self.prog = prog
        self.fallback = reason

    def advance(self, k, k1, carry):
        tic = time.perf_counter()
        for kk in range(k, k1):
            carry = self.prog.step(kk, k, carry)
        return carry, k1, time.perf_counter() - tic


class CompiledRunner(Runner):
    """The compiled engine, compiling on its first call and falling back to eager on failure."""

    engine = "compiled"

    def __init__(self, prog, block_size: Optional[int], device: torch.device):
        self.prog = prog
        self.block_size = block_size
        self.device = device
        self._inner = None
        self._layout: dict = {}
        self._compiled_info: dict = {}
        self._eager: Optional[EagerRunner] = None

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def advance(self, k, k1, carry):
        if self._eager is not None:
            return self._eager.advance(k, k1, carry)
        if self._inner is not None:
            tic = time.perf_counter()
            carry = Carry(self._inner(k, k1, carry.flat))
            self._sync()
            return carry, k1, time.perf_counter() - tic
        tic = time.perf_counter()
        try:
            self._inner, self._layout = compiled_runner(self.prog, carry.flat, self.block_size)
            # the first call compiles: one step, timed as the compile
            carry = Carry(self._inner(k, k + 1, carry.flat))
            self._sync()
        except Exception as exc:  # noqa: BLE001 - unavailable or failed: the eager engine, one warning
            self.close()
            self.compile_s += time.perf_counter() - tic
            self.fallback = describe_failure(exc)
            warn_once("compile-failed:" + self.fallback,
                      f"neuroadapt: compiled engine unavailable ({self.fallback}); running the eager engine "
                      f"instead (same results, slower)")
            self.engine = "eager"
            self._eager = EagerRunner(self.prog, self.fallback)
            return self._eager.advance(k, k1, carry)
        self.compile_s += time.perf_counter() - tic
        # "memory", "disk" or None (compiled in this run); kept past close()
        self._compiled_info = {"compile_cache": self._inner.cached, "trace_s": self._inner.trace_s,
                               **(self._layout or {})}
        return carry, k + 1, None

    def info(self) -> dict:
        out = super().info()
        if self._compiled_info:
            out.update(self._compiled_info)
        return out

    def close(self) -> None:
        if self._inner is not None:
            self._inner.close()
        self._inner = None


#: Members of one kernel up to which ``compile="auto"`` runs the C kernel for the rest of the run; a
#: larger batch runs it only until its AOTInductor package is built (``neuroadapt bench``, 2026-12-25: one
#: member, C kernel 64.2 k steps/s against the package's 11.7 k; 1024 members, 135 k against 959 k
#: run-steps/s).
CKERNEL_MAX_MEMBERS = 8
#: Build the C kernel only when the eager steps left would take longer than this many seconds
#: (environment ``NEUROADAPT_CKERNEL_MIN_S``): the trace, the code generation and the build cost
#: 0.55–1.0 s in a fresh process on a 2-core machine (shipped configs, 2026-12-25), about a third of this.
CKERNEL_MIN_REMAINING_S = 3.0
#: The part of that cost each run pays even when the kernel is built: the trace (0.3–0.7 s; a study's
#: tasks of one shape share the library, not the trace; :func:`neuroadapt.study.study.study_compile_env`).
CKERNEL_TRACE_S = 1.0


def _env_seconds(name: str, default: float) -> float:
    """The environment's ``name`` as seconds, ``default`` where it is unset or not a number."""
    import os

    try:
        return float(os.environ.get(name, default))
    except ValueError:
        return default


def ckernel_min_remaining_s() -> float:
    """:data:`CKERNEL_MIN_REMAINING_S`, or the environment's ``NEUROADAPT_CKERNEL_MIN_S`` where set."""
    return _env_seconds("NEUROADAPT_CKERNEL_MIN_S", CKERNEL_MIN_REMAINING_S)


def ckernel_available(device: torch.device) -> Optional[str]:
    """``None`` when the C kernel can run here, else why not (a device other than the CPU, no compiler)."""
    from .engine.ckernel import compiler

    if device.type != "cpu":
        return f"the C kernel runs on the CPU, not on {device.type}"
    if compiler() is None:
        return "no C compiler found (set CC, or install cc, gcc or clang)"
    return None


def ckernel_chunk(prog, carry, chunk=None, cached_only: bool = False):
    """The C kernel of a run's whole batch (:class:`~neuroadapt.sim.engine.ckernel.CKernelChunk`), built
    from ``chunk`` (a traced whole-batch :class:`~neuroadapt.sim.engine.CompiledChunk`) or from a new
    trace.  ``cached_only``: only when the fingerprint index gives the key and the kernel is built (no
    trace), else ``None``."""
    from .engine.ckernel import CKernelChunk, has_kernel
    from .engine.compiled import CompiledChunk

    if chunk is None:
        chunk = CompiledChunk(prog, carry, threads=1, trace_on_miss=not cached_only)
    if cached_only and not (chunk.ready and has_kernel(chunk.key)):
        return None
    return CKernelChunk(chunk, carry)


class CKernelRunner(Runner):
    """``compile="c"``: the C kernel, built on the first call; the eager engine where it cannot be."""

    engine = "ckernel"

    def __init__(self, prog, device: torch.device):
        self.prog = prog
        self.device = device
        self._inner = None
        self._eager: Optional[EagerRunner] = None
        self._info: dict = {}

    def advance(self, k, k1, carry):
        if self._eager is not None:
            return self._eager.advance(k, k1, carry)
        if self._inner is not None:
            tic = time.perf_counter()
            carry = Carry(self._inner(k, k1, carry.flat))
            return carry, k1, time.perf_counter() - tic
        tic = time.perf_counter()
        try:
            why = ckernel_available(self.device)
            if why is not None:
                raise RuntimeError(why)
            self._inner = ckernel_chunk(self.prog, carry.flat)
            carry = Carry(self._inner(k, k + 1, carry.flat))
        except Exception as exc:  # noqa: BLE001 - unavailable or untranslatable: the eager engine, one warning
            self.compile_s += time.perf_counter() - tic
            self.fallback = describe_failure(exc)
            warn_once("ckernel-failed:" + self.fallback,
                      f"neuroadapt: C kernel unavailable ({self.fallback}); running the eager engine instead "
                      f"(same results, slower)")
            self.engine = "eager"
            self._inner = None
            self._eager = EagerRunner(self.prog, self.fallback)
            return self._eager.advance(k, k1, carry)
        self.compile_s += time.perf_counter() - tic
        self._info = {"compile_cache": self._inner.cached, "trace_s": self._inner.chunk.trace_s}
        return carry, k + 1, None

    def info(self) -> dict:
        out = super().info()
        out.update(self._info)
        return out


#: Eager steps the automatic choice times before it decides (or fewer, when they take longer than
#: :data:`AUTO_PROBE_S` seconds).
AUTO_PROBE_STEPS = 200
AUTO_PROBE_S = 2.0
#: It decides after this many steps already when their time says the eager steps left would take
#: :data:`AUTO_EARLY_FACTOR` times the C kernel's threshold (the first step, which pays one-time
#: costs, is not timed): a long run then does not pay 180 more eager steps (0.5-0.7 s on a 2-core
#: machine) for an answer that is clear.
AUTO_EARLY_STEPS = 20
AUTO_EARLY_FACTOR = 3.0
#: Compile only when the eager steps left would take longer than this many seconds (environment
#: ``NEUROADAPT_COMPILE_MIN_S``): below it, the trace (seconds, in this process) and a compile that
#: cannot finish in time would not pay.
AUTO_MIN_REMAINING_S = 20.0
def auto_min_remaining_s() -> float:
    """:data:`AUTO_MIN_REMAINING_S`, or the environment's ``NEUROADAPT_COMPILE_MIN_S`` where set."""
    return _env_seconds("NEUROADAPT_COMPILE_MIN_S", AUTO_MIN_REMAINING_S)


def compile_detached() -> bool:
    """Whether a run that ends before its background compile leaves the compile to finish (the default),
    so that the next run of the same shape starts compiled, instead of stopping it and throwing the
    work away.  ``NEUROADAPT_COMPILE_DETACH=0`` stops it (the test suite's setting)."""
    import os

    return os.environ.get("NEUROADAPT_COMPILE_DETACH", "1").lower() not in ("0", "false", "no", "off")


#: Seconds of eager steps between two looks for the background package.
AUTO_SLICE_S = 0.5


class AutoRunner(Runner):
    """``compile="auto"``: eager at once, then the fastest engine that pays for itself.

    1. Before the first step, a run whose kernel is already built (the fingerprint index gives its key
       without a trace, :mod:`~neuroadapt.sim.engine.fingerprint`) starts on it: the C kernel for up to
       :data:`CKERNEL_MAX_MEMBERS` members, the AOTInductor package otherwise.
    2. Else (a threshold ``NEUROADAPT_CKERNEL_MIN_S=0`` builds the C kernel of a small batch at once)
       the first :data:`AUTO_PROBE_STEPS` steps run eagerly and are timed (the decision comes after
       :data:`AUTO_EARLY_STEPS` when they already show a long run).  When the eager steps left would take
       under :data:`CKERNEL_MIN_REMAINING_S` seconds, the run stays eager.
    3. Otherwise the step is traced (in this process) and built as a C kernel
       (:mod:`~neuroadapt.sim.engine.ckernel`, seconds), and the run goes on on it at once.
    4. A batch of more than :data:`CKERNEL_MAX_MEMBERS` members whose eager steps left would take over
       :data:`AUTO_MIN_REMAINING_S` seconds also has its AOTInductor package exported and compiled in a
       separate process (:class:`~neuroadapt.sim.engine.compiled.BackgroundCompile`) — cached, it is
       loaded at once — and switches to it when it is ready.  Where no C kernel can be built (an
       operation it does not translate, no C compiler), every run that long does so, eager meanwhile.
       A compile still running when the run ends is left to finish for the next run of the same shape
       (:func:`compile_detached`; ``NEUROADAPT_COMPILE_DETACH=0`` stops it instead).

    A build or compile that fails leaves the run on what it had (one warning).  The results equal the
    eager engine's to rounding (the kernels' ``exp``/``sin`` and the packages' contracted multiply-adds
    round differently in the last bit); ``compile=False`` gives the eager engine's bits.
    """

    def __init__(self, prog, block_size: Optional[int], device: torch.device, n_steps: int):
        self.prog = prog
        self.block_size = block_size
        self.device = device
        self.n_steps = n_steps
        self._eager = EagerRunner(prog)
        self._phase = "probe"
        self._inner = None
        self._ck = None
        self._ck_step_s: Optional[float] = None
        self._bg = None
        self._layout: dict = {}
        self._probe_steps = 0
        self._timed_steps = 0
        self._ck_failed = False
        self._tried_cached = False
        self._probe_s = 0.0
        self._step_s: Optional[float] = None
        self.auto: dict = {"decision": None, "switched_at_step": None, "background_compile_s": None,
                           "eager_step_s": None, "trace_s": None, "compile_cache": None,
                           "ckernel_s": None, "ckernel_cache": None, "ckernel_at_step": None,
                           "ckernel_step_s": None}

    @property
    def _small(self) -> bool:
        return self.prog.plan.B <= CKERNEL_MAX_MEMBERS

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def _stay_eager(self, why: str) -> None:
        self._phase = "eager"
        self.auto["decision"] = f"eager: {why}"

    def _start_ckernel(self, k: int, carry: Carry, chunk=None) -> bool:
        """Build the C kernel and run on it from step ``k``; ``False`` (with one warning) where it cannot."""
        tic = time.perf_counter()
        try:
            ck = ckernel_chunk(self.prog, carry.flat, chunk)
        except Exception as exc:  # noqa: BLE001 - an untranslatable op, a failed build: keep the other engines
            why = describe_failure(exc)
            warn_once("ckernel-failed:" + why, f"neuroadapt: C kernel unavailable ({why}); the run goes on "
                                               f"without it")
            self.auto["ckernel_s"] = time.perf_counter() - tic
            self.auto["ckernel_cache"] = f"failed: {why}"
            self._ck_failed = True
            return False
        self.compile_s += time.perf_counter() - tic
        self._use_ckernel(ck, k, ck.chunk.trace_s if self.auto["trace_s"] is None else self.auto["trace_s"])
        return True

    def _use_ckernel(self, ck, k: int, trace_s: float) -> None:
        """Run on the C kernel ``ck`` from step ``k`` on."""
        self._ck = ck
        self._phase = self.engine = "ckernel"
        self.auto.update(ckernel_s=ck.build_s, ckernel_cache=ck.cached, ckernel_at_step=k, trace_s=trace_s)

    def _ck_usable(self) -> bool:
        """The C kernel can be built here and has not failed for this run."""
        return not self._ck_failed and ckernel_available(self.device) is None

    def _always_ckernel(self, k: int) -> bool:
        """A threshold of 0 s: any eager time left is worth the C kernel, so a small batch of at least
        :data:`AUTO_EARLY_STEPS` steps builds it before its first step — the same bits whether the
        kernel was built before or not (what the test suite relies on)."""
        return (ckernel_min_remaining_s() <= 0 and self._small and self.n_steps - k >= AUTO_EARLY_STEPS
                and self._ck_usable())

    def _clear(self, k: int) -> bool:
        """After :data:`AUTO_EARLY_STEPS` steps: the eager steps left would clearly take long enough for
        the C kernel (:data:`AUTO_EARLY_FACTOR` times its threshold)."""
        if self._probe_steps != AUTO_EARLY_STEPS or not self._timed_steps:
            return False
        left = self._probe_s / self._timed_steps * (self.n_steps - k)
        return left >= AUTO_EARLY_FACTOR * ckernel_min_remaining_s() and self._ck_usable()

    def _decide(self, k: int, carry: Carry) -> None:
        from .engine import compile_available

        self._step_s = (self._probe_s / self._timed_steps) if self._timed_steps else self._probe_s
        self.auto["eager_step_s"] = self._step_s
        left = self._step_s * (self.n_steps - k)
        min_s, ck_min = auto_min_remaining_s(), ckernel_min_remaining_s()
        ck_ok = self._ck_usable()
        want_ck = ck_ok and left >= ck_min
        want_pkg = (not self._small or not ck_ok) and left >= min_s
        if not (want_ck or want_pkg):
            th = ck_min if (ck_ok and self._small) else (min(ck_min, min_s) if ck_ok else min_s)
            self._stay_eager(f"short run ({left:.3g} s of eager steps left < {th:g} s)")
            return
        if want_ck and (self._small or not want_pkg):
            # the C kernel for the rest of the run
            if self._start_ckernel(k, carry):
                self.auto["decision"] = "C kernel"
                return
            if left < min_s:
                self._stay_eager(f"C kernel unavailable, and {left:.3g} s of eager steps left < {min_s:g} s")
                return
        why = compile_available(self.device)
        if why is not None:
            self.fallback = why
            if want_ck and self._ck is None and self.auto["ckernel_cache"] is None and self._start_ckernel(k, carry):
                self.auto["decision"] = f"C kernel (compiled engine unavailable: {why})"
                return
            self._stay_eager(f"compiled engine unavailable ({why})")
            return
        tic = time.perf_counter()
        try:
            self._inner, self._layout = compiled_runner(self.prog, carry.flat, self.block_size)
            cached = self._inner.cached_package()
            self.auto["trace_s"] = self._inner.trace_s
            self.auto["compile_cache"] = cached
            if cached is not None:
                self._inner.load(self.device)
                self._switch(k, "compiled at once (package cached: %s)" % cached)
                self.compile_s += time.perf_counter() - tic
                return
            self._bg = self._inner.start_background(carry.flat)
        except Exception as exc:  # noqa: BLE001 - the step does not trace: stay eager, one warning
            self.compile_s += time.perf_counter() - tic
            self._fail(exc)
            return
        self.compile_s += time.perf_counter() - tic
        if want_ck and self._ck is None and self.auto["ckernel_cache"] is None:
            # the whole-batch chunk the package path traced, when it is one (else a trace of its own)
            chunk = self._inner if getattr(self._inner, "threads", None) == 1 and \
                getattr(self._inner, "gm", None) is not None else None
            if self._start_ckernel(k, carry, chunk):
                self.auto["decision"] = "C kernel while compiling in the background"
                return
        self._phase = "compiling"
        self.auto["decision"] = "eager while compiling in the background"

    def _try_cached(self, k: int, carry: Carry) -> bool:
        """Before the first step: switch at once when this run's kernel is built and the fingerprint
        index gives its key without a trace (:mod:`~neuroadapt.sim.engine.fingerprint`)."""
        from .engine import compile_available

        self._tried_cached = True  # once (a miss probes as usual)
        if self.n_steps - k < AUTO_PROBE_STEPS:
            return False
        if self._small and ckernel_available(self.device) is None:
            tic = time.perf_counter()
            try:
                ck = ckernel_chunk(self.prog, carry.flat, cached_only=True)
            except Exception:  # noqa: BLE001 - the usual path decides (and warns) after the probe
                ck = None
            self.compile_s += time.perf_counter() - tic
            if ck is not None:
                self._use_ckernel(ck, k, 0.0)
                self.auto["decision"] = (f"C kernel from the first step (built: {ck.cached}; key from the "
                                         f"fingerprint index, no trace)")
                return True
        if compile_available(self.device) is not None:
            return False
        tic = time.perf_counter()
        try:
            inner, layout = compiled_runner(self.prog, carry.flat, self.block_size, cached_only=True)
        except Exception:  # noqa: BLE001 - the usual path decides (and warns) after the probe
            inner = None
        if inner is None:
            self.compile_s += time.perf_counter() - tic
            return False
        cached = inner.cached_package()
        try:
            inner.load(self.device)
        except Exception:  # noqa: BLE001
            inner.close()
            self.compile_s += time.perf_counter() - tic
            return False
        self._inner, self._layout = inner, layout
        self.auto["trace_s"] = inner.trace_s
        self.auto["compile_cache"] = cached
        self.compile_s += time.perf_counter() - tic
        self._switch(k, f"compiled from the first step (package cached: {self.auto['compile_cache']}; key from "
                        f"the fingerprint index, no trace)")
        return True

    def _fail(self, exc_or_text) -> None:
        why = describe_failure(exc_or_text) if isinstance(exc_or_text, BaseException) else exc_or_text
        self.fallback = why
        on = "C kernel" if self._ck is not None else "eager engine"
        warn_once("compile-failed:" + why, f"neuroadapt: compiled engine unavailable ({why}); the run stays on "
                                           f"the {on}" + (" (same results, slower)" if self._ck is None else ""))
        if self._inner is not None:
            self._inner.close()
        self._inner = None
        if self._ck is not None:
            self._phase = "ckernel"
            self.auto["decision"] = f"C kernel (compile failed: {why})"
        else:
            self._stay_eager(f"compile failed ({why})")

    def _switch(self, k: int, decision: str) -> None:
        self._phase = "compiled"
        self.engine = "compiled"
        self.auto["switched_at_step"] = k
        self.auto["decision"] = decision

    def _poll(self, k: int) -> bool:
        """Look at the background compile; ``True`` when the run switched to its package."""
        done = self._bg.poll()
        if done is True:
            self.auto["background_compile_s"] = self._bg.elapsed_s
            self._bg = None
            try:
                self._inner.load(self.device)
            except Exception as exc:  # noqa: BLE001
                self._fail(exc)
                return False
            self._switch(k, "switched to the compiled engine when its package was ready" +
                         (" (C kernel meanwhile)" if self._ck is not None else ""))
            return True
        if done is False:
            err = self._bg.error
            self._bg = None
            self._fail(f"background compile failed: {err}")
        return False

    def advance(self, k, k1, carry):
        if self._phase == "compiled":
            tic = time.perf_counter()
            carry = Carry(self._inner(k, k1, carry.flat))
            self._sync()
            return carry, k1, time.perf_counter() - tic
        if self._phase == "probe" and not self._tried_cached and self._try_cached(k, carry):
            return self.advance(k, k1, carry)
        if self._phase == "probe" and self._probe_steps == 0 and self._always_ckernel(k) and \
                self._start_ckernel(k, carry):
            self.auto["decision"] = "C kernel from the first step (NEUROADAPT_CKERNEL_MIN_S = 0)"
            return self.advance(k, k1, carry)
        if self._phase == "probe":
            first = self._probe_steps == 0
            upto = 1 if first else (AUTO_EARLY_STEPS if self._probe_steps < AUTO_EARLY_STEPS else AUTO_PROBE_STEPS)
            kk = min(k1, k + upto - self._probe_steps)
            carry, kk, s = self._eager.advance(k, kk, carry)
            self._probe_steps += kk - k
            if not first:  # the first step's one-time costs are not the eager engine's rate
                self._timed_steps += kk - k
                self._probe_s += s
            if self._probe_steps >= AUTO_PROBE_STEPS or self._probe_s >= AUTO_PROBE_S or self._clear(kk):
                self._decide(kk, carry)
            return carry, kk, s
        if self._bg is not None and self._poll(k):
            return self.advance(k, k1, carry)
        if self._phase == "ckernel":
            if self._bg is not None:  # slices, to look for the package between them
                per = self._ck_step_s or 1e-5
                k1 = min(k1, k + max(1, int(AUTO_SLICE_S / per)))
            tic = time.perf_counter()
            carry = Carry(self._ck(k, k1, carry.flat))
            s = time.perf_counter() - tic
            if self._ck_step_s is None and k1 - k >= 50:
                self._ck_step_s = s / (k1 - k)
                self.auto["ckernel_step_s"] = self._ck_step_s
            return carry, k1, s
        if self._phase == "compiling":
            n = max(1, int(AUTO_SLICE_S / max(self._step_s or 1e-3, 1e-9)))
            return self._eager.advance(k, min(k1, k + n), carry)
        return self._eager.advance(k, k1, carry)

    def info(self) -> dict:
        out = super().info()
        out["auto"] = dict(self.auto)
        if self.engine == "compiled":  # kept past close(), which lets the package go
            out.update({"compile_cache": self.auto["compile_cache"], "trace_s": self.auto["trace_s"],
                        **(self._layout or {})})
        elif self.engine == "ckernel":
            out.update({"compile_cache": self.auto["ckernel_cache"], "trace_s": self.auto["trace_s"]})
        return out

    def close(self) -> None:
        if self._bg is not None:
            detach = compile_detached()
            if detach:
                self._bg.detach()  # the next runs (a study's next tasks) of this shape will use the package
            else:
                self._bg.cancel()
            self.auto["background_compile_s"] = None
            if self.auto["decision"] in ("eager while compiling in the background",
                                         "C kernel while compiling in the background"):
                on = "C kernel" if self._ck is not None else "eager"
                self.auto["decision"] = (f"{on}: the run ended before the background compile"
                                         + (" (left to finish for the next run of this shape)" if detach else ""))
            self._bg = None
        if self._inner is not None:
            self._inner.close()
        self._inner = None
        self._ck = None


def describe_failure(exc: BaseException) -> str:
    """``"Type: first line of the message (where)"``: why the compiled engine could not run, for the
    one warning and ``info["fallback"]`` (``where``: :func:`failing_line`, when in a block's code)."""
    text = str(exc).strip()
    why = f"{type(exc).__name__}: {text.splitlines()[0][:300]}" if text else type(exc).__name__
    where = failing_line(exc)
    return f"{why} ({where})" if where else why


def failing_line(exc: BaseException) -> Optional[str]:
    """Where in a block's code a trace or compilation failed: ``"in Block.method, file:line: source"``.

    The innermost frame of the traceback outside torch and outside neuroadapt's own engine, i.e. the
    line of the block (plant, controller, law, observer ...) that the compiled engine could not take;
    ``None`` when the failure is not in such code.
    """
    import os
    import traceback

    torch_dir = os.path.dirname(torch.__file__)
    sim_dir = os.path.dirname(os.path.abspath(__file__))
    found = None
    tb = exc.__traceback__
    while tb is not None:
        f = tb.tb_frame
        path = os.path.abspath(f.f_code.co_filename)
        if not path.startswith(torch_dir) and not path.startswith(sim_dir) and "/importlib/" not in path:
            found = (f, tb.tb_lineno, path)
        tb = tb.tb_next
    if found is None:
        return None
    f, line, path = found
    owner = f.f_locals.get("self")
    name = f"{type(owner).__name__}.{f.f_code.co_name}" if owner is not None else f.f_code.co_name
    src = (traceback.linecache.getline(path, line) or "").strip()
    short = os.path.relpath(path) if not os.path.relpath(path).startswith("..") else path
    return f"in {name}, {short}:{line}" + (f": {src[:120]}" if src else "")


def make_runner(engine: str, prog, reason: Optional[str] = None, block_size: Optional[int] = None,
                device: Optional[torch.device] = None) -> Runner:
    """The runner of ``engine`` (``"eager"``, ``"compiled"`` or ``"auto"``, as :meth:`ClosedLoop._choose_engine`
    decided)."""
    if engine == "compiled":
        return CompiledRunner(prog, block_size, device or torch.device("cpu"))
    if engine == "ckernel":
        return CKernelRunner(prog, device or torch.device("cpu"))
    if engine == "auto":
        return AutoRunner(prog, block_size, device or torch.device("cpu"), prog.plan.n_steps)
    return EagerRunner(prog, reason)
