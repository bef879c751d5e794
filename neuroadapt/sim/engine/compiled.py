"""The compiled chunk: the traced step run for a chunk of steps inside one AOTInductor ``while_loop``,
with its on-disk and in-process package cache.
"""
from __future__ import annotations

import hashlib
import os
import re
import time as _time
import warnings
from typing import Callable, Dict, Optional, Sequence, Tuple

import torch

from .carry import Carry, Packer, PoolCarry
from .graph import check_no_member_constants, lift_and_fold, pool_constants, trace
from .program import StepProgram, warn_once

Tensor = torch.Tensor

_COMPILED: Dict[tuple, Callable] = {}
#: Bump when the generated chunk's calling convention changes (part of the cache key).
ENGINE_VERSION = "2"
#: Inductor settings of the CPU kernels (part of the cache key).  No vectorised loop tails: the
#: per-member (B, 2) arrays of a second-order plant would otherwise run as 8-lane masked vectors
#: holding 2 values (a masked load/store is a copy through a temporary); ``fp-contract=fast`` lets
#: the compiler fuse multiply-adds (results differ from the eager engine by rounding only).  On the
#: wing-rock benchmark, one block of 256 members on one thread: 542 k run-steps/s with inductor's
#: defaults, 605 k without tail vectorisation, 684 k with both settings.
CPU_INDUCTOR_CONFIGS = {"cpp.enable_loop_tail_vec": False, "cpp.enable_floating_point_contract_flag": "fast"}


def _meta(v: Tensor) -> tuple:
    return (tuple(v.shape), str(v.dtype), str(v.device), tuple(v.stride()))


def cache_dir() -> str:
    """Directory of the compiled-chunk cache (``NEUROADAPT_CACHE_DIR``, default ``<inductor cache>/neuroadapt``,
    the inductor cache being ``TORCHINDUCTOR_CACHE_DIR`` or ``<tmp>/torchinductor_<user>`` as inductor
    has it; worked out here so that a run loading a cached package does not import inductor)."""
    d = os.environ.get("NEUROADAPT_CACHE_DIR")
    if d:
        return d
    ind = os.environ.get("TORCHINDUCTOR_CACHE_DIR")
    if not ind:
        import getpass
        import re
        import tempfile

        try:
            user = getpass.getuser()
        except (KeyError, ModuleNotFoundError, OSError):  # pragma: no cover - no user name
            user = f"uid_{os.getuid()}" if hasattr(os, "getuid") else "unknown_user"
        ind = os.path.join(tempfile.gettempdir(), "torchinductor_" + re.sub(r'[\\/:*?"<>|]', "_", user))
    return os.path.join(os.path.abspath(ind), "neuroadapt")


def compile_cache_info() -> dict:
    """What the compiled engine caches and where (see the module docstring)."""
    d = cache_dir()
    n = len([f for f in os.listdir(d) if f.endswith(".pt2")]) if os.path.isdir(d) else 0
    return {"cache_dir": d, "packages_on_disk": n, "in_process_entries": len(_COMPILED)}


def compile_available(device: torch.device) -> Optional[str]:
    """``None`` when the compiled engine can be tried on ``device``, else the reason it cannot."""
    if os.environ.get("NEUROADAPT_COMPILE", "").lower() in ("0", "false", "no", "off"):
        return "disabled by NEUROADAPT_COMPILE"
    import importlib.util

    try:
        # found, not imported: importing inductor takes about two seconds, which a run that loads a
        # cached package does not need (the background compile process imports it)
        if importlib.util.find_spec("torch._inductor") is None or not hasattr(torch._C, "_aoti"):
            return "this torch has no AOTInductor (torch._inductor / torch._C._aoti)"
        from torch._higher_order_ops import while_loop  # noqa: F401
        from torch.fx.experimental.proxy_tensor import make_fx  # noqa: F401
    except Exception as exc:
        return f"torch compilation stack not importable ({type(exc).__name__}: {exc})"
    if device.type == "cpu":
        import shutil

        cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++") or shutil.which("clang++")
        if not cxx:
            return "no C++ compiler found for inductor's CPU backend"
    return None


class _Chunk(torch.nn.Module):
    """``forward(k0, k1, *carry, *consts)``: the traced step run for k = k0 .. k1 − 1 in a while loop."""

    def __init__(self, gm: torch.fx.GraphModule, n_carry: int):
        super().__init__()
        self.gm = gm
        self.n_carry = n_carry

    def forward(self, k0, k1, *args):
        from torch._higher_order_ops import while_loop

        n = self.n_carry
        carry, consts = args[:n], args[n:]

        def cond(k, *c):
            return k < k1

        def body(k, *c):
            return tuple(self.gm(k, k0, *c, *consts))

        out = while_loop(cond, body, (k0.clone(),) + tuple(carry))
        return tuple(out[1:])


class CompiledChunk:
    """A compiled ``chunk(k0, k1, carry) -> carry`` running steps ``k0 .. k1 - 1`` of a program.

    The step is recorded by :func:`~neuroadapt.sim.engine.tracer.record` (the aten calls of one step,
    the graph ``make_fx`` gives; a branch on a tensor value fails the recording instead of being baked
    in), rewritten by
    :func:`lift_and_fold`, exported with :func:`torch.export.export` and compiled ahead of time by
    AOTInductor (``torch._inductor.aoti_compile_and_package``): C++ kernels and a C++ driver that
    runs the while loop, for CPU; Triton kernels for CUDA.  Packages are kept under
    :func:`cache_dir`, keyed by a hash of the traced graph, the input shapes/dtypes/devices, the
    thread count and the torch version, and loaded on a later run with the same key (inductor's
    own FX-graph cache does not take graphs with a ``while_loop``).

    The loop-carried state travels as one flat pool per dtype (:class:`Packer`) and the lifted
    constants likewise (:func:`pool_constants`): the C++ driver of the while loop assigns a tensor
    handle per carried tensor per iteration, so three pools instead of a few dozen tensors cut the
    fixed per-step cost (about 1.3x more steps/s at B = 1 on the wing-rock case, bit-identical
    results).
    """

    def __init__(self, program: StepProgram, carry0: Dict[str, Tensor], threads: Optional[int] = None,
                 runners: int = 1, forbid_size: Optional[int] = None, trace_on_miss: bool = True):
        from .fingerprint import fingerprint

        self.threads = int(threads) if threads else torch.get_num_threads()
        self.runners = max(1, int(runners))
        self.names = list(carry0)
        dev = program.plan.device
        self.packer = Packer(carry0)
        self.n_carry = len(self.packer.dtypes)
        self._like = [torch.empty(v.shape, dtype=v.dtype, device="meta") for v in self.packer.pack(carry0)]
        self._program, self._carry0, self._forbid = program, carry0, forbid_size
        self.gm = None
        self.key: Optional[str] = None
        self.consts: list = []
        self.cached: Optional[str] = None
        self.compile_s = 0.0
        self.n_calls = 0
        self.fn = None
        tic = _time.perf_counter()
        self.fingerprint = fingerprint(
            ("chunk", ENGINE_VERSION, CPU_INDUCTOR_CONFIGS, str(dev), self.threads, self.runners, forbid_size),
            [(n, _meta(v)) for n, v in carry0.items()], program.plan, program.stepper, program.loop)
        #: the traced graph's key came from the fingerprint index (no trace in this process)
        self.from_index = self._read_index()
        if not self.from_index and trace_on_miss:
            self.trace()
        self.trace_s = _time.perf_counter() - tic

    @property
    def ready(self) -> bool:
        """The key is known (traced, or found in the fingerprint index)."""
        return self.key is not None

    def trace(self) -> None:
        """Trace the step (:func:`~neuroadapt.sim.engine.graph.trace`), rewrite it and key it."""
        program, carry0, packer = self._program, self._carry0, self.packer
        dev = program.plan.device

        def flat_step(k, k0, *pools):
            out = program.step(k, k0, Carry(packer.unpack(pools)))
            return (k + 1,) + tuple(packer.pack(out.flat))

        k_ex = torch.zeros((), dtype=torch.long, device=dev)
        pools0 = packer.pack(carry0)
        with torch.no_grad():
            gm = trace(flat_step, k_ex, k_ex.clone(), *pools0)
            if self._forbid is not None:
                check_no_member_constants(gm, self._forbid)
            gm, consts = lift_and_fold(gm)
            gm, self.consts = pool_constants(gm, 2 + self.n_carry, consts)
        h = hashlib.sha256()
        for part in (ENGINE_VERSION, torch.__version__, gm.code, str(dev), str(self.threads), repr(CPU_INDUCTOR_CONFIGS),
                     repr([_meta(v) for v in pools0]), repr([_meta(v) for v in self.consts])):
            h.update(part.encode())
            h.update(b"\0")
        self.key = h.hexdigest()[:32]
        self.gm = gm
        self._write_index()

    # ------------------------------------------------------------------ fingerprint index
    def _index_path(self) -> Optional[str]:
        return os.path.join(cache_dir(), f"index-{self.fingerprint}.pt") if self.fingerprint else None

    def _read_index(self) -> bool:
        """Take the key and the lifted constants from the index entry of this fingerprint, when there is
        one and its package or its C kernel (:mod:`~neuroadapt.sim.engine.ckernel`) is built."""
        path = self._index_path()
        if path is None or not os.path.exists(path):
            return False
        try:
            entry = torch.load(path, weights_only=True)
            key, consts = str(entry["key"]), list(entry["consts"])
        except Exception:  # noqa: BLE001 - an unreadable entry is a miss (it is rewritten after the trace)
            return False
        if (key, self.runners) not in _COMPILED and not os.path.exists(os.path.join(cache_dir(), f"chunk-{key}.pt2")):
            from .ckernel import has_kernel

            if not has_kernel(key):  # neither its package nor its C kernel is built
                return False
        dev = self._program.plan.device
        self.key, self.consts = key, [c.to(dev) for c in consts]
        return True

    def _write_index(self) -> None:
        path = self._index_path()
        if path is None:
            return
        try:
            os.makedirs(os.path.dirname(path), exist_ok=True)
            tmp = f"{path}.{os.getpid()}.tmp"
            torch.save({"key": self.key, "consts": [c.cpu() if c.device.type != "cpu" else c for c in self.consts]},
                       tmp)
            os.replace(tmp, path)
        except OSError:  # a read-only cache: runs are traced each time, nothing else changes
            pass

    # ------------------------------------------------------------------ packages
    def package_path(self) -> str:
        """Where this chunk's package lives in the on-disk cache (:func:`cache_dir`)."""
        return os.path.join(cache_dir(), f"chunk-{self.key}.pt2")

    def _job(self, carry: Dict[str, Tensor]) -> dict:
        """What :func:`compile_package` needs: the traced graph, example inputs and the inductor settings."""
        if self.gm is None:
            self.trace()
        dev = carry["y"].device
        k0 = torch.zeros((), dtype=torch.long, device=dev)
        args = (k0, k0 + 1, *self.packer.pack(carry), *self.consts)
        configs = dict(CPU_INDUCTOR_CONFIGS, **{"cpp.threads": self.threads}) if dev.type == "cpu" else {}
        return {"gm": self.gm, "n_carry": self.n_carry, "args": args, "configs": configs,
                "path": self.package_path()}

    def cached_package(self) -> Optional[str]:
        """``"memory"`` or ``"disk"`` when the package is already built (nothing to compile), else ``None``."""
        if (self.key, self.runners) in _COMPILED:
            return "memory"
        return "disk" if os.path.exists(self.package_path()) else None

    def load_or_compile(self, carry: Dict[str, Tensor]) -> None:
        """Load the package from the in-process or on-disk cache, or export and compile it (in this process)."""
        tic = _time.perf_counter()
        self.cached = self.cached_package()
        if self.cached is None:
            compile_package(**self._job(carry))
        self.load(carry["y"].device)
        self.compile_s = _time.perf_counter() - tic

    def start_background(self, carry: Dict[str, Tensor]) -> "BackgroundCompile":
        """Export and compile the package in a separate Python process (see :class:`BackgroundCompile`)."""
        return BackgroundCompile(self._job(carry))

    def load(self, device: torch.device) -> None:
        """Load the built package (from the in-process table or :meth:`package_path`)."""
        mkey = (self.key, self.runners)
        if mkey in _COMPILED:
            self.fn = _COMPILED[mkey]
            return
        path = self.package_path()
        self.fn = None
        if self.runners > 1 and device.type == "cpu":
            self.fn = self._c_runner(path)
        if self.fn is None:
            self.fn = load_package(path)
        _COMPILED[mkey] = self.fn

    def _c_runner(self, path: str) -> Optional[Callable]:
        """The package run through AOTInductor's C interface (concurrent calls from several threads;
        the Python loader holds the GIL), or ``None`` (with one warning) where that is unavailable."""
        from .aoti_c import ContainerRunner, UnsupportedPackage, extract_library

        so = path[:-4] + ".so"
        try:
            if not os.path.exists(so):
                extract_library(path, so)
            runner = ContainerRunner(so, self.runners)
        except (UnsupportedPackage, OSError) as exc:
            warn_once("aoti-c:" + type(exc).__name__,
                      f"neuroadapt: member blocks run one at a time ({exc}); the Python loader of "
                      f"AOTInductor packages holds the GIL")
            return None
        like = self._like
        return lambda *args: runner(args, like)

    def __call__(self, k0: int, k1: int, carry: Dict[str, Tensor]) -> Dict[str, Tensor]:
        if self.fn is None:
            self.load_or_compile(carry)
        dev = carry["y"].device
        a = torch.tensor(k0, dtype=torch.long, device=dev)
        b = torch.tensor(k1, dtype=torch.long, device=dev)
        pools = carry.pools_for(self) if isinstance(carry, PoolCarry) else None
        if pools is None:
            pools = self.packer.pack(carry)
        with torch.no_grad():
            out = self.fn(a, b, *pools, *self.consts)
        self.n_calls += 1
        return PoolCarry(self.packer.views(out), out, self)

    def close(self) -> None:
        """Nothing to release (the runner protocol of ``ClosedLoop._run``; see :meth:`BlockedChunk.close`)."""


class load_package:
    """A compiled chunk's package, called as ``fn(*tensors) -> tuple of tensors``.

    AOTInductor's own loader (``torch._inductor.aoti_load_package``) imports inductor (about two
    seconds) and flattens and unflattens its arguments through pytrees on every call; a chunk's
    inputs and outputs are flat tuples of tensors, so the package's C++ runner
    (``torch._C._aoti.AOTIModelPackageLoader``) is called directly.

    Parameters
    ----------
    path : str
        The ``.pt2`` package.
    """

    def __init__(self, path: str):
        self.loader = torch._C._aoti.AOTIModelPackageLoader(path, "model", False, 1, -1)

    def __call__(self, *args: Tensor) -> Tuple[Tensor, ...]:
        return tuple(self.loader.boxed_run(list(args)))


def compile_package(gm: torch.fx.GraphModule, n_carry: int, args: tuple, configs: dict, path: str) -> str:
    """Export the chunk of traced step ``gm`` and compile it with AOTInductor into the package ``path``.

    Written under a temporary name and moved into place, so a reader never sees a partial package and
    two processes compiling the same key do not collide.  Returns ``path``.
    """
    d = os.path.dirname(path)
    os.makedirs(d, exist_ok=True)
    tmp = os.path.join(d, f".{os.path.basename(path)[:-4]}-{os.getpid()}.pt2")
    import torch._inductor
    import torch.export

    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ep = torch.export.export(_Chunk(gm, n_carry), args, strict=False)
        torch._inductor.aoti_compile_and_package(ep, package_path=tmp, inductor_configs=configs)
    os.replace(tmp, path)
    return path


_EXC_LINE = re.compile(r"^[A-Za-z_][\w.]*(Error|Exception|Unsupported|Interrupt|Exit)\w*: \S")


def error_line(lines: Sequence[str]) -> Optional[str]:
    """The line of a failed process's log that says what failed: the last ``SomeError: message`` line
    (torch's errors end with hints such as "Use tlparse to see full graph", which say nothing of the
    cause), else the last line; at most 300 characters, ``None`` for an empty log."""
    lines = [ln.strip() for ln in lines if ln.strip()]
    for ln in reversed(lines):
        if _EXC_LINE.match(ln):
            return ln[:300]
    return lines[-1][:300] if lines else None


class BackgroundCompile:
    """:func:`compile_package` in a separate Python process, so that the run goes on meanwhile.

    The traced graph and example inputs are saved to a job file next to the package (``torch.save``
    of the ``GraphModule``), and ``python -m neuroadapt.sim.engine.compiled JOB`` exports and compiles
    it.  Export and inductor's code generation are Python-heavy: in a thread they would take the GIL
    from the eager steps; in their own process they take another core (the C++ compiler runs in its
    own processes in either case).

    One compile per package: a lock file ``chunk-<key>.lock`` next to the package holds the compiling
    process's id.  Where another live process holds it (the other tasks of a study, two runs started
    together), this one waits for that package instead of compiling it again; a lock whose process is
    gone is taken over.

    Parameters
    ----------
    job : dict
        ``{"gm", "n_carry", "args", "configs", "path"}`` (what :meth:`CompiledChunk._job` gives).
    """

    def __init__(self, job: dict):
        self.path = job["path"]
        self.lock_path = self.path[:-4] + ".lock"
        self.started = _time.perf_counter()
        self.error: Optional[str] = None
        self._result: Optional[bool] = None
        self._job = job
        self.proc = None
        self._log = None
        #: this process started the compile (else it waits for another process's)
        self.owner = False
        self._start()

    def _start(self) -> None:
        import subprocess
        import sys

        if not _take_lock(self.lock_path):
            return
        d = os.path.dirname(self.path)
        self.job_path = os.path.join(d, f".job-{os.path.basename(self.path)[:-4]}-{os.getpid()}.pt")
        torch.save(dict(self._job, lock=self.lock_path), self.job_path)
        self.log_path = self.job_path[:-3] + ".log"
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen([sys.executable, "-m", "neuroadapt.sim.engine.compiled", self.job_path],
                                     stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        _write_lock(self.lock_path, self.proc.pid)
        self.owner = True

    def poll(self) -> Optional[bool]:
        """``None`` while compiling, ``True`` when the package is in place, ``False`` when it failed (:attr:`error`)."""
        if self._result is not None:
            return self._result
        if not self.owner:
            if os.path.exists(self.path):
                self._result = True
                return True
            self._start()  # the other process's lock is gone without a package: compile here
            return None
        rc = self.proc.poll()
        if rc is None:
            return None
        ok = rc == 0 and os.path.exists(self.path)
        self._result = ok
        if not ok:
            try:
                with open(self.log_path) as fh:
                    lines = [ln.strip() for ln in fh if ln.strip()]
            except OSError:
                lines = []
            self.error = error_line(lines) or f"the compile process exited with status {rc}"
        self._cleanup()
        return ok

    @property
    def elapsed_s(self) -> float:
        return _time.perf_counter() - self.started

    def cancel(self) -> None:
        """Stop the compile process (a run that ended first); the package is not written."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except Exception:  # pragma: no cover - a process that ignores SIGTERM
                self.proc.kill()
        self._cleanup()

    def detach(self) -> None:
        """Leave a running compile to finish on its own (it writes the package, then removes its job,
        log and lock files): what a study's tasks do, since the next tasks of the same shape use it."""
        if self.proc is not None and self.proc.poll() is None:
            if self._log is not None and not self._log.closed:
                self._log.close()
            return
        self._cleanup()

    def _cleanup(self) -> None:
        if self._log is not None and not self._log.closed:
            self._log.close()
        if self.owner:
            for f in (self.job_path, self.log_path, self.lock_path):
                try:
                    os.remove(f)
                except OSError:
                    pass


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - alive, another user's
        return True
    return True


def _write_lock(path: str, pid: int) -> None:
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as fh:
        fh.write(str(pid))
    os.replace(tmp, path)


def _take_lock(path: str) -> bool:
    """Create the lock file ``path`` (holding this process's id); ``False`` when a live process holds it."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                with open(path) as fh:
                    pid = int(fh.read().strip() or "0")
            except (OSError, ValueError):
                pid = 0
            if pid and _pid_alive(pid):
                return False
            try:  # a stale lock: its process is gone
                os.remove(path)
            except OSError:
                pass
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        return True
    return False


#: how much a background compile process yields the cores (``os.nice`` increment); ``NEUROADAPT_COMPILE_NICE``
DEFAULT_NICE = 5


def compile_niceness() -> int:
    """The ``os.nice`` increment of a background compile: ``NEUROADAPT_COMPILE_NICE`` (0–19) or
    :data:`DEFAULT_NICE`."""
    v = os.environ.get("NEUROADAPT_COMPILE_NICE", "")
    try:
        return min(19, max(0, int(v))) if v.strip() else DEFAULT_NICE
    except ValueError:
        return DEFAULT_NICE


def _main(argv=None) -> int:
    """``python -m neuroadapt.sim.engine.compiled JOB``: compile the package a job file describes."""
    import sys

    argv = sys.argv[1:] if argv is None else argv
    # what the parent process had imported when it traced: the pickled graph module and the export
    # refer to these lazily imported parts of torch
    import torch._inductor  # noqa: F401
    import torch.export  # noqa: F401
    import torch.fx.experimental.proxy_tensor  # noqa: F401
    from torch._higher_order_ops import while_loop  # noqa: F401
    try:
        import torch._higher_order_ops.triton_kernel_wrap  # noqa: F401
    except ImportError:  # pragma: no cover - not in every torch build
        pass
    try:  # a compile yields the cores to the run it serves (and to what a user does after a detached one)
        os.nice(compile_niceness())
    except (AttributeError, OSError):  # pragma: no cover - not on every platform
        pass
    job = torch.load(argv[0], weights_only=False)
    lock = job.pop("lock", None)
    ok = False
    try:
        compile_package(**job)
        ok = True
    finally:
        # a detached compile cleans up after itself (its parent may have moved on); a failed one leaves
        # its log for the parent to report
        for f in (argv[0], argv[0][:-3] + ".log" if ok else None, lock):
            if f:
                try:
                    os.remove(f)
                except OSError:
                    pass
    return 0


if __name__ == "__main__":  # pragma: no cover - run as a separate process by BackgroundCompile
    raise SystemExit(_main())
