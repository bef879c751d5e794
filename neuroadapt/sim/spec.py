"""Typed, self-validating run options shared by the config path and the Python API.

A run is described by three small frozen objects, each checked when it is made:

* :class:`SimSpec` — what is simulated: horizon ``T``, step ``dt``, batch size, integrator,
  sampling period, input delays, divergence bound, final window of the metrics;
* :class:`Recording` — what is kept: decimation, extra signals, streaming to a file;
* :class:`EngineOptions` — how it is computed: eager or compiled engine, member blocks, chunk
  length, dtype, device.

``neuroadapt.config`` builds them from a config's ``sim`` section and
:meth:`neuroadapt.sim.ClosedLoop.simulate` builds them from its keyword arguments, so a bad
value gets the same :class:`~neuroadapt.errors.ConfigError` (field ``sim.<key>``, the value
quoted) whichever way it comes in.

Horizon rounding: the run takes ``N = round(T / dt)`` steps and covers ``N · dt`` seconds;
:attr:`SimSpec.horizon` is that time, and the config path writes it into the resolved config
when it differs from the ``T`` given (a ``T`` that is not a multiple of ``dt`` is rounded, not
refused).

Examples
--------
>>> spec = SimSpec(T=1.0, dt=1e-3, batch=4)
>>> spec.n_steps
1000
>>> SimSpec(T=1.0, dt=0.0)
Traceback (most recent call last):
...
neuroadapt.errors.ConfigError: sim.dt: must be a number > 0, got 0.0
"""
from __future__ import annotations

import math
import reprlib
from dataclasses import dataclass, fields
from typing import Optional, Tuple, Union

import numpy as np
import torch

from ..errors import ConfigError

_short = reprlib.Repr()
_short.maxstring, _short.maxother, _short.maxlist, _short.maxlevel = 60, 60, 8, 3


def show(value) -> str:
    """A bounded ``repr`` for error messages (never the whole of a huge value)."""
    return _short.repr(value)


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def positive(field: str, v, allow_none: bool = False) -> Optional[float]:
    """``v`` as a float > 0 (finite), or ``None`` when allowed."""
    if v is None and allow_none:
        return None
    if not _is_number(v) or not math.isfinite(float(v)) or v <= 0:
        raise ConfigError(field, f"must be a number > 0, got {show(v)}")
    return float(v)


def integer(field: str, v, minimum: int = 1, allow_none: bool = False, what: str = "") -> Optional[int]:
    """``v`` as an int >= ``minimum`` (a float such as 2.0 or 2.5 is refused, not converted)."""
    if v is None and allow_none:
        return None
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < minimum:
        raise ConfigError(field, f"must be an integer >= {minimum}{what}, got {show(v)}")
    return int(v)


@dataclass(frozen=True)
class SimSpec:
    """What one run simulates.

    Parameters
    ----------
    T : float
        Final time, s (> 0).  The run takes ``round(T / dt)`` steps (see :attr:`horizon`).
    dt : float
        Integration step, s (> 0, at most ``T``).
    batch : int
        Number of members ``B`` (>= 1).
    method : {"rk4", "euler", "heun"}
        Fixed-step integrator.
    control_period : float, optional
        Controller sample period ``Ts``, s: a positive integer multiple of ``dt`` (zero-order hold).
    delay : float or sequence of float, optional
        Input delay, s, one for all members or one per member (>= 0, finite).
    bound : float
        Divergence bound on ``|plant.x|`` (> 0).
    final_window : float
        Fraction in (0, 1] of the run, at its end, over which the ``*_final`` metrics are taken.
    """

    T: float
    dt: float
    batch: int = 1
    method: str = "rk4"
    control_period: Optional[float] = None
    delay: Union[None, float, Tuple[float, ...]] = None
    bound: float = 1e8
    final_window: float = 0.2

    def __post_init__(self):
        from .integrators import STEPPERS

        set_ = object.__setattr__
        set_(self, "T", positive("sim.T", self.T))
        set_(self, "dt", positive("sim.dt", self.dt))
        if self.dt > self.T:
            raise ConfigError("sim.dt", f"dt = {self.dt:g} is larger than T = {self.T:g}")
        set_(self, "batch", integer("sim.batch", self.batch))
        if not isinstance(self.method, str) or self.method not in STEPPERS:
            raise ConfigError("sim.method", f"must be one of {', '.join(sorted(STEPPERS))}, got {show(self.method)}")
        cp = positive("sim.control_period", self.control_period, allow_none=True)
        if cp is not None:
            ratio = cp / self.dt
            if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio):
                raise ConfigError("sim.control_period", f"must be a positive integer multiple of dt = {self.dt:g}, "
                                                        f"got {show(self.control_period)}")
        set_(self, "control_period", cp)
        set_(self, "delay", self._check_delay(self.delay))
        set_(self, "bound", positive("sim.bound", self.bound))
        fw = self.final_window
        if not _is_number(fw) or not (0 < fw <= 1):
            raise ConfigError("sim.final_window", f"must be a fraction in (0, 1], got {show(fw)}")
        set_(self, "final_window", float(fw))

    def _check_delay(self, d):
        if d is None:
            return None
        if isinstance(d, torch.Tensor):
            d = d.detach().cpu().tolist()
        elif isinstance(d, np.ndarray):
            d = d.tolist()
        if _is_number(d):
            vals = [float(d)]
        elif isinstance(d, (list, tuple)) and d and all(_is_number(x) for x in d):
            vals = [float(x) for x in d]
        else:
            raise ConfigError("sim.delay", f"expected a delay in seconds or one per batch member, got {show(d)}")
        if any(not math.isfinite(v) or v < 0 for v in vals):
            raise ConfigError("sim.delay", f"delays must be finite and >= 0, got {show(d)}")
        if len(vals) not in (1, self.batch):
            raise ConfigError("sim.delay", f"expected a scalar or {self.batch} delays (the batch), got {len(vals)}")
        return vals[0] if _is_number(d) else tuple(vals)

    @property
    def n_steps(self) -> int:
        """Number of integration steps, ``round(T / dt)``."""
        return max(1, int(round(self.T / self.dt)))

    @property
    def horizon(self) -> float:
        """The time the run covers, ``n_steps · dt`` (equal to ``T`` when ``T`` is a multiple of ``dt``)."""
        n = self.n_steps
        return self.T if abs(n * self.dt - self.T) <= 1e-12 * self.T else n * self.dt

    @property
    def ns(self) -> int:
        """Integration steps per control sample (1 without ``control_period``)."""
        return 1 if self.control_period is None else int(round(self.control_period / self.dt))

    @property
    def held(self) -> bool:
        """Whether the command is held between samples (sampled or delayed mode)."""
        return self.control_period is not None or self.delay is not None

    def delay_steps(self, device=None) -> torch.Tensor:
        """``(B,)`` int64 delays in steps, ``round(delay / dt)`` (zeros without a delay)."""
        if self.delay is None:
            return torch.zeros(self.batch, dtype=torch.long, device=device)
        d = torch.as_tensor(self.delay, dtype=torch.float64).reshape(-1).expand(self.batch)
        return torch.round(d / self.dt).long().to(device)


@dataclass(frozen=True)
class Recording:
    """What a run keeps of its trajectory.

    Parameters
    ----------
    record_every : int
        Decimation of the record (>= 1); the metrics are accumulated at every step regardless.
    record : tuple of str, optional
        Signals or states to record in full besides the defaults (states and signals of at most 16
        entries per member; larger states are recorded as their norm).
    stream_to : str, optional
        ``.npz`` or ``.h5`` file the record is written to in chunks instead of memory.
    stream_chunk : int
        Samples buffered between writes when streaming (>= 1).
    """

    record_every: int = 1
    record: Optional[Tuple[str, ...]] = None
    stream_to: Optional[str] = None
    stream_chunk: int = 256

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "record_every", integer("sim.record_every", self.record_every))
        rec = self.record
        if rec is not None:
            if isinstance(rec, str) or not isinstance(rec, (list, tuple)) or not all(isinstance(r, str) for r in rec):
                raise ConfigError("sim.record", f"expected a list of signal names, got {show(rec)}")
            set_(self, "record", tuple(rec))
        st = self.stream_to
        if st is not None:
            st = str(st)
            if not st.endswith((".npz", ".h5", ".hdf5")):
                raise ConfigError("sim.stream_to", f"must name a .npz or .h5 file, got {show(self.stream_to)}")
            set_(self, "stream_to", st)
        set_(self, "stream_chunk", integer("sim.stream_chunk", self.stream_chunk))


DTYPES = {"float64": torch.float64, "float32": torch.float32}


@dataclass(frozen=True)
class EngineOptions:
    """How a run is computed.

    Parameters
    ----------
    compile : {"auto", True, False, "c"}
        Engine: eager (``False``), compiled by AOTInductor (``True``), the C kernel (``"c"``: the traced
        step built by the system C compiler in seconds, :mod:`neuroadapt.sim.engine.ckernel`) or chosen
        from the run's length and batch (``"auto"``, :class:`neuroadapt.sim.runners.AutoRunner`).
    block_size : int, optional
        Compiled engine on CPU: members per block (0: the batch as one kernel; ``None``: from the
        state width).
    chunk_steps : int, optional
        Most steps one compiled call advances (default 20000).
    dtype : torch.dtype or {"float64", "float32"}
    device : str or torch.device
        ``"cpu"``, ``"cuda"``, ``"cuda:1"``…; a device this machine lacks is an error.
    """

    compile: Union[str, bool] = "auto"
    block_size: Optional[int] = None
    chunk_steps: Optional[int] = None
    dtype: torch.dtype = torch.float64
    device: Union[str, torch.device] = "cpu"

    def __post_init__(self):
        set_ = object.__setattr__
        if self.compile not in ("auto", True, False, "c") or isinstance(self.compile, (int, float)) \
                and not isinstance(self.compile, bool):
            raise ConfigError("sim.compile", f"must be 'auto', true, false or 'c', got {show(self.compile)}")
        set_(self, "block_size", integer("sim.block_size", self.block_size, minimum=0, allow_none=True,
                                         what=" (0: the batch as one kernel) or null for the default"))
        set_(self, "chunk_steps", integer("sim.chunk_steps", self.chunk_steps, allow_none=True))
        dt_ = DTYPES.get(self.dtype, self.dtype) if isinstance(self.dtype, str) else self.dtype
        if dt_ not in (torch.float64, torch.float32):
            raise ConfigError("sim.dtype", f"must be float64 or float32, got {show(self.dtype)}")
        set_(self, "dtype", dt_)
        set_(self, "device", self._check_device(self.device))

    @staticmethod
    def _check_device(device) -> torch.device:
        try:
            dev = torch.device(device)
        except (RuntimeError, TypeError, ValueError):
            raise ConfigError("sim.device", f"not a torch device: {show(device)} (use 'cpu', 'cuda' or "
                                            f"'cuda:N')") from None
        if dev.type == "cpu":
            return dev
        if dev.type == "cuda":
            if not torch.cuda.is_available():
                raise ConfigError("sim.device", f"{show(str(device))}: CUDA is not available on this machine")
            if dev.index is None:
                dev = torch.device("cuda", torch.cuda.current_device())
            if dev.index >= torch.cuda.device_count():
                raise ConfigError("sim.device", f"{show(str(device))}: this machine has "
                                                f"{torch.cuda.device_count()} CUDA device(s)")
            return dev
        raise ConfigError("sim.device", f"unsupported device {show(str(device))} (use 'cpu' or 'cuda[:N]')")

    @property
    def dtype_name(self) -> str:
        return str(self.dtype).replace("torch.", "")


def spec_fields(cls) -> Tuple[str, ...]:
    """Field names of a spec class, in order."""
    return tuple(f.name for f in fields(cls))


def split_options(options: dict) -> Tuple[SimSpec, Recording, EngineOptions]:
    """Build the three spec objects from one flat mapping of their fields (a config's ``sim`` keys).

    Keys not belonging to any of them are ignored (the caller checks unknown keys).
    """
    parts = []
    for cls in (SimSpec, Recording, EngineOptions):
        kw = {k: options[k] for k in spec_fields(cls) if k in options}
        parts.append(cls(**kw))
    return tuple(parts)
