"""The closed loop: one simulator for every controller.

:class:`ClosedLoop` wires a plant, an optional reference command and reference model,
an optional observer, a controller and optional actuators, and integrates the joint
continuous state with one fixed-step integrator (RK4 by default) under
``torch.no_grad()``.  A run of ``B`` members is one call: every state has a leading
batch dimension.

Clock
-----
The loop owns time.  ``dt`` is the integration step.  Three modes for the control
signal that reaches the plant:

* **continuous** (default, no ``control_period`` and no ``delay``): the controller
  output is evaluated at every integrator stage;
* **sampled** (``control_period=Ts``, an integer multiple of ``dt``): the controller
  output is computed at the sample instants ``k Ts`` and held (zero-order hold);
  discrete states of every block are updated at the same instants;
* **delayed** (``delay`` given, per member, seconds): the held command enters a ring
  buffer and the plant receives the command of ``round(tau / dt)`` steps earlier.
  A delay implies at least a ZOH at ``dt``.

Continuous adaptive weights are integrated with the plant in every mode (their law
sees the current state); a block may add an exact update of a stiff linear part
(see :meth:`neuroadapt.sim.Block.exact_update`), applied after each step with the
signals at the start of the step (Lie splitting, first order in ``dt``, unconditionally
stable for the split part).

Divergence guard
----------------
After each step a member whose continuous state has a non-finite entry, or whose
plant state exceeds ``bound`` in absolute value, is frozen at its last finite state,
flagged with the time and the reason, and excluded from the metrics from then on.
The other members are unaffected.
"""
from __future__ import annotations

import contextlib
import logging
import math
import os
import types
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch

from ..errors import BuildError, ConfigError, NeuroadaptError
from .block import Block, Signals, StateDecl, batched
from .engine import ACC_NAMES, REASONS, RunPlan, StepProgram, compile_available, warn_once
from .recorder import make_recorder
from .runners import make_runner
from .spec import EngineOptions, Recording, SimSpec, show, spec_fields
from .trajectory import FORMAT_VERSION, Trajectory

Tensor = torch.Tensor
#: Per-member states larger than this are recorded as their Frobenius norm unless asked for by name.
RECORD_FULL_MAX = 16


log = logging.getLogger("neuroadapt.sim")

#: A run estimated to take longer than this (s) is announced on stderr.
LONG_RUN_S = 600.0


def _available_memory() -> int:
    """Bytes of memory available to a new allocation (``MemAvailable``; half the physical memory where the
    system does not say)."""
    env = os.environ.get("NEUROADAPT_RECORD_MAX_BYTES")
    if env:
        return int(float(env))
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        return 2 ** 34


#: Record slots of a run's carry (:attr:`~neuroadapt.sim.engine.RunPlan.rec_slots`): at most this
#: many record instants per runner call, and at most :data:`RECORD_SLOT_ELEMENTS` recorded entries over
#: all slots and members (a compiled step selects into every slot, so the slots cost entries per step).
RECORD_SLOTS_MAX = 64
RECORD_SLOT_ELEMENTS = 4096


def record_slots(B: int, width: int) -> int:
    """Record slots for a kernel of ``B`` members of ``width`` recorded entries each: one compiled call
    per slot-full of record instants instead of one per instant (at ``record_every = 1`` on the
    wing-rock case at B = 1, 64 steps per call instead of one).

    ``B`` is the members of one kernel (a member block's size on CPU, see :func:`kernel_members`), and
    the run's length does not enter: the slots are a shape of the compiled step, so runs of any length
    and batches that split into the same blocks share one package."""
    by_size = RECORD_SLOT_ELEMENTS // max(1, int(B) * int(width))
    return int(max(1, min(RECORD_SLOTS_MAX, by_size)))


def kernel_members(B: int, device: torch.device, block_size: Optional[int], width: int) -> int:
    """Members per compiled kernel of a run of ``B`` members: the member block's size on CPU
    (:func:`~neuroadapt.sim.engine.plan_blocks` on the torch threads), the whole batch elsewhere."""
    if device.type != "cpu":
        return int(B)
    from .engine import plan_blocks

    nb = plan_blocks(int(B), max(1, torch.get_num_threads()), block_size, width=int(width))
    return -(-int(B) // nb)


def check_record_memory(samples: int, batch: int, per_sample: int, record_every: int) -> None:
    """Refuse (``ConfigError`` naming ``sim.record_every``) a record held in memory that would not fit:
    ``samples × batch × per_sample`` float64 values against the memory available."""
    need = 8 * samples * batch * per_sample
    have = _available_memory()
    if need > 0.8 * have:
        raise ConfigError("sim.record_every", f"recording every {record_every} step(s) would hold "
                                              f"{need / 2 ** 30:.3g} GiB in memory ({samples} samples x {batch} "
                                              f"members x {per_sample} values) but {have / 2 ** 30:.3g} GiB are "
                                              f"available; raise sim.record_every or set sim.stream_to")


def _say_if_long(remaining_s: float, engine: str, per_step_s: float) -> None:
    if remaining_s > LONG_RUN_S:
        hint = "; compile: true runs long runs faster" if engine == "eager" else ""
        log.warning(f"this run is estimated to take {remaining_s / 60:.0f} more minutes "
                    f"({per_step_s * 1e3:.3g} ms per step, {engine} engine{hint})")


@contextlib.contextmanager
def _guard(where: str, when: str):
    """Turn an exception that is not already a neuroadapt error into a :class:`BuildError` naming ``where``."""
    try:
        yield
    except NeuroadaptError:
        raise
    except Exception as exc:  # noqa: BLE001 - reported with the block it came from
        text = str(exc).strip()
        msg = text.splitlines()[0][:300] if text else ""
        raise BuildError(f"{where}: failed {when}: {type(exc).__name__}: {msg}") from None


_SKIP = (type, types.FunctionType, types.MethodType, types.ModuleType, types.BuiltinFunctionType,
         str, bytes, int, float, complex, bool, torch.dtype, torch.device)
_HIDDEN = ("_modules", "_buffers", "_parameters")


def _children(obj):
    if isinstance(obj, dict):
        return list(obj.items()), obj.__setitem__
    if isinstance(obj, list):
        return list(enumerate(obj)), obj.__setitem__
    if hasattr(obj, "__dict__") and not isinstance(obj, _SKIP):
        d = vars(obj)
        return list(d.items()), d.__setitem__
    return [], None


def _walk_tensors(root, prefix: str, max_depth: int = 8):
    """``(dotted path, setter, key, tensor)`` for every tensor reachable from ``root`` through
    attributes, dicts and lists (module internals ``_modules``/``_buffers``/``_parameters`` left out of
    the path: ``controller.network.centres``)."""
    seen: set = set()
    stack = [(root, prefix, 0)]
    while stack:
        obj, path, depth = stack.pop()
        if depth > max_depth or id(obj) in seen or isinstance(obj, _SKIP):
            continue
        seen.add(id(obj))
        items, setter = _children(obj)
        for key, v in items:
            sub = path if key in _HIDDEN else (f"{path}[{key}]" if isinstance(key, int) else f"{path}.{key}")
            if isinstance(v, torch.Tensor):
                yield sub, setter, key, v
            else:
                stack.append((v, sub, depth + 1))


def _private(path: str) -> bool:
    """Whether a dotted path from :func:`_walk_tensors` passes through a private attribute (``_name``)."""
    return any(part.startswith("_") for part in path.replace("[", ".").split("."))


def _walk_objects(root, max_depth: int = 8):
    """Every non-tensor object reachable from ``root`` (``root`` first)."""
    seen: set = set()
    stack = [(root, 0)]
    while stack:
        obj, depth = stack.pop()
        if depth > max_depth or id(obj) in seen or isinstance(obj, (_SKIP, torch.Tensor)):
            continue
        seen.add(id(obj))
        yield obj
        items, _ = _children(obj)
        stack.extend((v, depth + 1) for _, v in items)


def _spec_from(cls, obj, given: dict, name: str):
    """``obj`` (a spec object) or one built from the keyword shorthands in ``given``; both at once is an
    error unless the shorthands are left at their defaults."""
    from dataclasses import MISSING, fields

    names = spec_fields(cls)
    if obj is None:
        for k in ("T", "dt"):
            if k in names and given[k] is None:
                raise ConfigError(f"sim.{k}", f"required ({'final time' if k == 'T' else 'integration step'}, s)")
        return cls(**{k: given[k] for k in names if not (given[k] is None and k in ("T", "dt"))})
    if not isinstance(obj, cls):
        raise ConfigError(name, f"expected a {cls.__name__}, got {show(obj)}")
    for f in fields(cls):
        v, d = given[f.name], (None if f.default is MISSING else f.default)
        if v is d or (isinstance(v, (str, int, float, bool)) and v == d and type(v) is type(d)):
            continue
        raise ConfigError(name, f"give {f.name} in the {cls.__name__} or as a keyword, not both")
    return obj


@dataclass
class SimResult:
    """What a run returns.

    Attributes
    ----------
    trajectory : Trajectory
        Decimated record.
    metrics : dict
        Step-accurate accumulators turned into metrics (see :mod:`neuroadapt.analysis.metrics`).
    diverged : ndarray of bool, shape (B,)
    diverged_time : ndarray of float, shape (B,)
        Time of divergence in seconds, ``nan`` for members that did not diverge.
    diverged_reason : list of str
    final_state : dict of str -> Tensor
    wall_time : float
        Seconds spent in the stepping loop.
    """

    trajectory: Trajectory
    accum: Dict[str, np.ndarray]
    diverged: np.ndarray
    diverged_time: np.ndarray
    diverged_reason: List[str]
    final_state: Dict[str, Tensor]
    wall_time: float
    info: dict = field(default_factory=dict)

    def metrics(self, **kwargs) -> dict:
        """Metrics of the run (:func:`neuroadapt.analysis.compute_metrics`)."""
        from ..analysis.metrics import compute_metrics

        return compute_metrics(self, **kwargs)

    def metrics_frame(self, metrics=None, params=None, **kwargs):
        """Metrics as a :class:`pandas.DataFrame`, one row per member (extra ``[data]``); see
        :func:`neuroadapt.interop.data.metrics_frame`."""
        from ..interop.data import metrics_frame

        return metrics_frame(self, metrics, params, **kwargs)

    def __repr__(self) -> str:
        from ..interop.display import as_text, result_summary

        return as_text(*result_summary(self))

    def _repr_html_(self) -> str:
        from ..interop.display import as_html, result_summary

        return as_html(*result_summary(self))


class ClosedLoop:
    """Plant + controller (+ reference, reference model, observer, actuators) as one system.

    Parameters
    ----------
    plant : Block
        Writes ``x`` and ``y``; reads ``u_plant``.
    controller : Block
        Writes ``u`` (and usually ``e``, ``u_ad``); reads whatever it declares.
    reference : callable, optional
        ``r(t) -> (B, p_r)`` command (see :mod:`neuroadapt.reference`).
    ref_model : Block, optional
        Reference model writing ``x_m``.
    observer : Block, optional
        Writes ``xhat``.
    actuators : Block or sequence of Block, optional
        Applied in order to ``u_plant`` (which starts as the held/delayed command ``u_cmd``).
    sensor : Block or sequence of Block, optional
        Between the plant and the observer: writes the measured output ``y_meas`` that observers and
        output-feedback controllers read in place of the plant's ``y`` (:mod:`neuroadapt.sensors`; a
        sequence of stages becomes a :class:`~neuroadapt.sensors.SensorChain`).
    """

    def __init__(self, plant: Block, controller: Block, reference=None, ref_model: Optional[Block] = None,
                 observer: Optional[Block] = None, actuators: Optional[Sequence[Block] | Block] = None,
                 sensor: Optional[Sequence[Block] | Block] = None):
        if actuators is None:
            actuators = []
        elif isinstance(actuators, Block):
            actuators = [actuators]
        if sensor is not None and not isinstance(sensor, Block):
            from ..sensors import SensorChain

            sensor = SensorChain(sensor)
        self.plant = plant
        self.controller = controller
        self.reference = reference
        self.ref_model = ref_model
        self.observer = observer
        self.sensor = sensor
        self.actuators = list(actuators)
        self.blocks: Dict[str, Block] = {}
        if ref_model is not None:
            self.blocks["ref"] = ref_model
        self.blocks["plant"] = plant
        if sensor is not None:
            self.blocks["sensor"] = sensor
        if observer is not None:
            self.blocks["obs"] = observer
        self.blocks["ctrl"] = controller
        for i, a in enumerate(self.actuators):
            self.blocks[f"act{i}" if len(self.actuators) > 1 else "act"] = a
        for slot, blk in self.blocks.items():
            if not isinstance(blk, Block):
                raise BuildError(f"{slot}: expected a neuroadapt Block, got {type(blk).__name__}")
            blk.slot = slot
        sections = {id(b): sec for sec, b in self._sections()}
        for blk in self.blocks.values():
            with _guard(f"{sections[id(blk)]} ({type(blk).__name__})", "when the loop was built"):
                blk.bind(self)
        self._check_wiring()
        self._layout()

    def _check_wiring(self) -> None:
        """Refuse a block whose declared reads (:attr:`Block.reads`) are not written before it in the loop
        order (reference → reference model → plant → sensor → observer → controller → actuators), naming the
        reader and, when a later block writes the signal, that block too."""
        order = [(sec, blk) for sec, blk in self._sections() if sec != "reference"]
        order = [o for o in order if not o[0].startswith("actuators")] + \
                [o for o in order if o[0].startswith("actuators")]
        written = {"t"} | ({"r"} if self.reference is not None else set())
        complete = True  # every block so far declared what it writes
        for i, (sec, blk) in enumerate(order):
            for want in blk.declared("reads") or ():
                options = want.split("|")
                if any(o in written for o in options) or not complete:
                    continue
                later = [f"{s2} ({type(b2).__name__})" for s2, b2 in order[i + 1:]
                         if set(options) & set(b2.declared("writes") or ())]
                where = (f"; {later[0]} writes it, but only after {sec} in the loop order" if later else
                         "; no block of this loop writes it")
                raise BuildError(f"{sec} ({type(blk).__name__}) reads signal {want!r}{where} (written before it: "
                                 f"{', '.join(sorted(written))})")
            w = blk.declared("writes")
            if w is None:
                complete = False
            else:
                written |= set(w)
            if blk.slot == "ctrl":
                written |= {"u_cmd", "u_plant"}

    def __repr__(self) -> str:
        from ..interop.display import as_text, loop_summary

        return as_text(*loop_summary(self))

    def _repr_html_(self) -> str:
        from ..interop.display import as_html, loop_summary

        return as_html(*loop_summary(self))

    # ------------------------------------------------------------------ layout
    def _layout(self):
        self.cont: List[tuple] = []  # (key, slot, name, offset, shape, size)
        self.disc: List[tuple] = []
        off = 0
        for slot, blk in self.blocks.items():
            for name, decl in blk.state_decl().items():
                if not isinstance(decl, StateDecl):
                    raise BuildError(f"{slot}.{name}: state_decl must map names to StateDecl, got {decl!r}")
                key = f"{slot}.{name}"
                if decl.kind == "continuous":
                    self.cont.append((key, slot, name, off, tuple(decl.shape), decl.size))
                    off += decl.size
                else:
                    self.disc.append((key, slot, name, None, tuple(decl.shape), decl.size))
        self.n_cont = off
        px = [c for c in self.cont if c[0] == "plant.x"]
        self._plant_slice = (px[0][3], px[0][3] + px[0][5]) if px else None
        self.exact_blocks = [(slot, b) for slot, b in self.blocks.items() if b.has_exact_update]

    def state_names(self) -> List[str]:
        """Names of every state, continuous then discrete (``"plant.x"``, ``"ctrl.Theta"``...)."""
        return [c[0] for c in self.cont] + [d[0] for d in self.disc]

    def signal_names(self, batch: int = 1) -> List[str]:
        """Names of the signals the loop publishes: one probe evaluation at t = 0 from the initial state
        (what ``simulate(record=[...])`` accepts besides :meth:`state_names`)."""
        with torch.no_grad():
            S0 = self.initial_state(batch)
            per = self.unpack(self.pack(S0, batch))
            for key, slot, name, *_ in self.disc:
                per[slot][name] = S0[key]
            return sorted(self._probe(torch.zeros((), dtype=torch.float64), per, batch))

    # ------------------------------------------------------------------ state
    def initial_state(self, batch: int, dtype=torch.float64, device="cpu") -> Dict[str, Tensor]:
        """Every block's initial state, batched: ``{"plant.x": (B, n), ...}``."""
        S = {}
        device = torch.device(device)
        for slot, blk in self.blocks.items():
            init = blk.initial_state(batch, dtype, device)
            decl = blk.state_decl()
            for name, d in decl.items():
                if name not in init:
                    raise BuildError(f"{slot}.{name}: declared in state_decl but not returned by initial_state")
                S[f"{slot}.{name}"] = batched(torch.as_tensor(init[name], dtype=dtype, device=device),
                                              batch, d.shape, f"{slot}.{name} initial value")
        return S

    def pack(self, S: Dict[str, Tensor], B: int) -> Tensor:
        parts = [S[k].reshape(B, -1) for k, *_ in self.cont]
        return torch.cat(parts, dim=1) if parts else torch.zeros(B, 0, dtype=torch.float64)

    def unpack(self, y: Tensor) -> Dict[str, Dict[str, Tensor]]:
        B = y.shape[0]
        per: Dict[str, Dict[str, Tensor]] = {slot: {} for slot in self.blocks}
        for key, slot, name, off, shape, size in self.cont:
            per[slot][name] = y[:, off:off + size].reshape(B, *shape)
        return per

    # ------------------------------------------------------------------ evaluation
    def outputs(self, t: Tensor, per: Dict[str, Dict[str, Tensor]], u_cmd: Optional[Tensor]) -> Signals:
        """Evaluate every block's output in loop order; ``u_cmd`` overrides the controller's ``u``
        on its way to the plant (held / delayed mode)."""
        sig: Signals = {"t": t}
        if self.reference is not None:
            sig["r"] = self.reference(t)
        for slot, blk in self.blocks.items():
            if slot.startswith("act"):
                continue
            sig.update(blk.output(t, per[slot], sig))
            if slot == "ctrl":
                if "u" not in sig:
                    raise BuildError(f"controller {type(blk).__name__} wrote no signal 'u'")
                sig["u_cmd"] = sig["u"] if u_cmd is None else u_cmd
                sig["u_plant"] = sig["u_cmd"]
        for slot, blk in self.blocks.items():
            if slot.startswith("act"):
                sig.update(blk.output(t, per[slot], sig))
        return sig

    def _error_sources(self, sig0: Signals):
        """``(track, has_est, notes)``: how the tracking error of the metrics is formed (see
        :class:`~neuroadapt.sim.engine.RunPlan`), whether the estimation error is accumulated, and a note
        when an observer's estimate cannot be corrected out of the controller's ``e``."""
        notes: List[str] = []
        if self.observer is None or "xhat" not in sig0 or "x" not in sig0:
            return "e", False, notes
        x, xh = sig0["x"], sig0["xhat"]
        has_est = tuple(x.shape) == tuple(xh.shape)
        if "e" not in sig0:
            return "e", has_est, notes
        if has_est and tuple(sig0["e"].shape) == tuple(x.shape):
            return "e+x-xhat", has_est, notes
        notes.append(f"tracking metrics use the controller's e, which is formed from the observer's estimate "
                     f"(e {tuple(sig0['e'].shape)[1:]} vs x {tuple(x.shape)[1:]}, xhat {tuple(xh.shape)[1:]})")
        return "e", has_est, notes

    def _probe(self, t0: Tensor, per, B: int) -> Signals:
        """The first evaluation of every block, each call guarded: a block that raises (a shape
        mismatch, a missing signal) is a :class:`BuildError` naming its section and class, not a raw
        torch error mid-run.  Returns the signals at ``t0``."""
        sig: Signals = {"t": t0}
        where = "reference"
        try:
            if self.reference is not None:
                sig["r"] = self.reference(t0)
            for sec, blk in self._sections():
                if sec == "reference":
                    continue
                where = f"{sec} ({type(blk).__name__})"
                if sec.startswith("actuators"):
                    continue
                sig.update(blk.output(t0, per[blk.slot], sig))
                if blk.slot == "ctrl":
                    if "u" not in sig:
                        raise BuildError(f"controller {type(blk).__name__} wrote no signal 'u'")
                    sig["u_cmd"] = sig["u_plant"] = sig["u"]
            for sec, blk in self._sections():
                if sec.startswith("actuators"):
                    where = f"{sec} ({type(blk).__name__})"
                    sig.update(blk.output(t0, per[blk.slot], sig))
            secs = {blk.slot: sec for sec, blk in self._sections() if sec != "reference"}
            cache: dict = {}
            for key, slot, name, _, shape, size in self.cont:
                where = f"{secs[slot]} ({type(self.blocks[slot]).__name__}).derivative"
                if slot not in cache:
                    cache[slot] = self.blocks[slot].derivative(t0, per[slot], sig)
                d = cache[slot]
                if name not in d:
                    raise BuildError(f"{key}: block {type(self.blocks[slot]).__name__} returned no derivative "
                                     f"for its continuous state {name!r}")
                got = tuple(d[name].shape)
                if d[name].numel() != B * size:
                    raise BuildError(f"{where}: returns shape {got} for {key!r}, which is declared {tuple(shape)} per "
                                     f"member (expected {(B,) + tuple(shape)}): a per-member parameter with more "
                                     f"members than the batch ({B})?")
        except (ConfigError, BuildError):
            raise
        except KeyError as exc:
            raise BuildError(f"{where}: reads signal {exc.args[0]!r}, which no block before it writes; signals "
                             f"at that point: {', '.join(sorted(k for k in sig if k != 't'))}") from None
        except Exception as exc:  # noqa: BLE001 - reported with the block that raised
            msg = str(exc).strip().splitlines()[0][:300] if str(exc).strip() else ""
            raise BuildError(f"{where}: failed on its first evaluation: {type(exc).__name__}: {msg}") from None
        return sig

    def derivatives(self, t: Tensor, per, sig: Signals, B: int) -> Tensor:
        parts = []
        cache = {}
        for key, slot, name, off, shape, size in self.cont:
            if slot not in cache:
                cache[slot] = self.blocks[slot].derivative(t, per[slot], sig)
            d = cache[slot]
            if name not in d:
                raise BuildError(f"{key}: block {type(self.blocks[slot]).__name__} returned no derivative "
                                 f"for its continuous state {name!r}")
            parts.append(d[name].reshape(B, -1))
        return torch.cat(parts, dim=1)

    # ------------------------------------------------------------------ run
    def simulate(self, T: Optional[float] = None, dt: Optional[float] = None, batch: int = 1, method: str = "rk4",
                 control_period: Optional[float] = None, delay=None, bound: float = 1e8,
                 record_every: int = 1, record: Optional[Sequence[str]] = None,
                 final_window: float = 0.2, dtype: torch.dtype = torch.float64, device="cpu",
                 progress: Optional[bool] = None, state0: Optional[Dict[str, Tensor]] = None, *,
                 compile="auto", stream_to: Optional[str] = None, stream_chunk: int = 256,
                 chunk_steps: Optional[int] = None, block_size: Optional[int] = None,
                 spec: Optional[SimSpec] = None, recording: Optional[Recording] = None,
                 engine: Optional[EngineOptions] = None) -> SimResult:
        """Run the loop from t = 0 to ``T`` with step ``dt``.

        Parameters
        ----------
        T, dt : float
            Final time and integration step, seconds.  ``T / dt`` is rounded to an integer step count.
        batch : int
            Number of members ``B``.
        method : {"rk4", "euler", "heun"}
        control_period : float, optional
            Controller sample period ``Ts`` (multiple of ``dt``); ZOH between samples.
        delay : float or array (B,), optional
            Input time delay per member, seconds (quantised to ``dt``).
        bound : float
            Divergence bound on ``|plant.x|``.
        record_every : int
            Decimation of the recording (metrics are computed at every step regardless).
        record : sequence of str, optional
            Names to record in full in addition to the defaults (states and signals of at most
            16 entries per member; larger states are recorded as their norm ``"<name>.norm"``).
        final_window : float
            Fraction of the run at its end over which the ``*_final`` metrics are taken.
        dtype : torch.dtype
            ``torch.float64`` (default) or ``torch.float32``.
        device : str or torch.device
            Where the run's tensors live (``"cpu"``, ``"cuda"``, ``"cuda:1"`` …); blocks are moved
            there for the run.
        progress : bool, optional
            Show a progress bar.
        state0 : dict, optional
            Initial states overriding the blocks' ``initial_state`` (same names as :meth:`state_names`).
        compile : {"auto", True, False, "c"}
            Engine.  ``False``: the eager engine (a Python loop over steps).  ``True``: the compiled
            engine (:mod:`neuroadapt.sim.engine`: the step traced once and run in chunks by an
            AOTInductor package, 25–60 s to build per shape).  ``"c"``: the C kernel (the same traced
            step written out as C and built by the system compiler in about a second,
            :mod:`neuroadapt.sim.engine.ckernel`).  ``"auto"`` (default): eager at once; when the first
            steps show the eager steps left would take more than ``NEUROADAPT_CKERNEL_MIN_S`` seconds
            (3 by default) the run goes on on the C kernel, and a batch of more than 8 members whose
            eager steps left exceed ``NEUROADAPT_COMPILE_MIN_S`` (20 s) also has its package compiled in
            another process meanwhile and switches to it when ready
            (:class:`~neuroadapt.sim.runners.AutoRunner`; ``SimResult.info["auto"]`` says what
            happened).  ``NEUROADAPT_COMPILE=1`` compiles every run up front, ``=0`` none.  When an
            engine is unavailable or fails the run goes on on the next one, with one warning; every
            engine gives the eager engine's result to rounding.
        stream_to : str, optional
            Write the record to this ``.npz`` or ``.h5`` file in chunks instead of holding it in
            memory; the returned trajectory reads signals from the file when asked.
        stream_chunk : int
            Samples buffered between writes when streaming.
        chunk_steps : int, optional
            Most steps one compiled call advances (default 20000); a call also ends at every
            record instant.
        block_size : int, optional
            Compiled engine on CPU: members per block (default: about 13 800 continuous states per
            block, 256 members of the 54-state wing-rock case, see
            :func:`neuroadapt.sim.engine.plan_blocks`).  The batch runs as blocks of at most this many
            members, each block's chunk on one thread with single-threaded kernels, the blocks spread
            over ``torch.get_num_threads()`` threads.  ``0`` runs the whole batch as one kernel
            parallelised inside by OpenMP (also what a step with per-member tensor parameters gets).

        Returns
        -------
        SimResult
            ``info`` holds ``steps_per_s`` (steady state, compilation excluded), ``engine``
            (``"compiled"`` or ``"eager"``), ``compile_s`` (tracing + compilation, 0 for eager),
            ``fallback`` (why the eager engine ran instead, if it did) and ``n_steps``; compiled runs
            add ``blocks``, ``block_size``, ``threads`` and ``blocking`` (why the batch is not split
            into member blocks, ``None`` when it is).
        """
        given = {"T": T, "dt": dt, "batch": batch, "method": method, "control_period": control_period,
                 "delay": delay, "bound": bound, "final_window": final_window, "record_every": record_every,
                 "record": record, "stream_to": stream_to, "stream_chunk": stream_chunk, "compile": compile,
                 "block_size": block_size, "chunk_steps": chunk_steps, "dtype": dtype, "device": device}
        spec = _spec_from(SimSpec, spec, given, "spec")
        recording = _spec_from(Recording, recording, given, "recording")
        engine = _spec_from(EngineOptions, engine, given, "engine")
        return self.run(spec, recording, engine, progress=progress, state0=state0)

    def run(self, spec: SimSpec, recording: Optional[Recording] = None, engine: Optional[EngineOptions] = None,
            progress: Optional[bool] = None, state0: Optional[Dict[str, Tensor]] = None) -> SimResult:
        """Run the loop as the spec objects say (what :meth:`simulate` calls after building them).

        The blocks are checked against the run before the first step (:meth:`check`): a per-member
        parameter whose length is not the batch, a network whose features disagree with its
        ``n_features``, a float32 tensor in a float64 run, a block whose first evaluation fails — each
        a :class:`~neuroadapt.errors.ConfigError` or :class:`~neuroadapt.errors.BuildError` naming the
        block and the field.
        """
        recording = recording or Recording()
        engine = engine or EngineOptions()
        changes = self._cast_blocks(engine.device, engine.dtype)
        try:
            self.check(spec.batch, engine.dtype, spec)
            return self._run(spec, recording, engine, progress, state0)
        finally:
            self._restore(changes)

    def _sections(self):
        """``(config section, block)`` of every block and the reference command, for error messages."""
        names = {"ref": "ref_model", "plant": "plant", "sensor": "sensor", "obs": "observer", "ctrl": "controller"}
        acts = [k for k in self.blocks if k.startswith("act")]
        for slot, blk in self.blocks.items():
            sec = names.get(slot) or (f"actuators[{acts.index(slot)}]" if len(acts) > 1 else "actuators[0]")
            yield sec, blk
        if self.reference is not None:
            yield "reference", self.reference

    def _cast_blocks(self, device: torch.device, dtype: torch.dtype) -> list:
        """Move every tensor the blocks hold (buffers and plain attributes, laws and terms included)
        to ``device`` and, for float32 runs, float64 tensors to float32.  Returns what to restore.

        A float32 tensor (a buffer, parameter or public attribute) in a float64 run is a
        :class:`ConfigError` naming the block and attribute (it would make the run float32 in places, or fail
        mid-run on mixed dtypes); private attributes (``_name``, such as a constructor's raw input kept
        beside the converted value) are moved to the device only."""
        changes: list = []

        def conv(v):
            nv = v
            if v.device != device:
                nv = nv.to(device)
            if dtype == torch.float32 and v.dtype == torch.float64:
                nv = nv.to(torch.float32)
            if nv is not v and isinstance(v, torch.nn.Parameter):
                nv = torch.nn.Parameter(nv, requires_grad=v.requires_grad)
            return nv

        try:
            for sec, blk in self._sections():
                for path, setter, key, v in _walk_tensors(blk, sec):
                    if dtype == torch.float64 and v.dtype in (torch.float32, torch.float16, torch.bfloat16) \
                            and not _private(path):
                        raise ConfigError(path, f"is a {str(v.dtype).replace('torch.', '')} tensor of "
                                                f"{type(blk).__name__} in a float64 run; make it float64 (or run "
                                                f"with dtype float32)")
                    nv = conv(v)
                    if nv is not v:
                        changes.append((setter, key, v))
                        setter(key, nv)
        except BaseException:
            self._restore(changes)
            raise
        return changes

    def check(self, batch: int, dtype: torch.dtype = torch.float64, spec: Optional[SimSpec] = None) -> None:
        """Check the blocks against a run of ``batch`` members before any step is taken.

        Every object the blocks hold that has a ``check_batch(batch)`` method (an
        :class:`~neuroadapt.laws.AdaptiveLaw`: per-member Γ, σ, μ, ν), a ``check_features(dtype)``
        method (an :class:`~neuroadapt.approximators.Approximator`: the width of ``features`` against
        ``n_features``) or, given the run's ``spec``, a ``check_spec(spec)`` method (a sampled observer:
        its period against ``control_period``) is asked; they raise naming the field.
        """
        seen: set = set()
        for sec, blk in self._sections():
            for obj in _walk_objects(blk):
                if id(obj) in seen:
                    continue
                seen.add(id(obj))
                if callable(getattr(obj, "check_batch", None)) and not isinstance(obj, type):
                    obj.check_batch(batch)
                if callable(getattr(obj, "check_features", None)) and not isinstance(obj, type):
                    obj.check_features(dtype)
                if spec is not None and callable(getattr(obj, "check_spec", None)) and not isinstance(obj, type):
                    obj.check_spec(spec)

    @staticmethod
    def _restore(changes: list) -> None:
        for setter, key, v in reversed(changes):
            setter(key, v)

    def _run(self, spec: SimSpec, recording: Recording, engine_opts: EngineOptions, progress, state0) -> SimResult:
        T, dt, B, method = spec.horizon, spec.dt, spec.batch, spec.method
        n_steps, ns, held, bound, final_window = spec.n_steps, spec.ns, spec.held, spec.bound, spec.final_window
        control_period, delay = spec.control_period, spec.delay
        record_every, record = recording.record_every, recording.record
        stream_to, stream_chunk = recording.stream_to, recording.stream_chunk
        compile, block_size, chunk_steps = engine_opts.compile, engine_opts.block_size, engine_opts.chunk_steps
        dtype, device = engine_opts.dtype, engine_opts.device
        d_steps = spec.delay_steps(device)
        L = int(d_steps.max().item()) + 1
        with torch.no_grad():
            with _guard("initial state", f"for a batch of {B}"):
                S0 = self.initial_state(B, dtype, device)
                if state0:
                    for k, v in state0.items():
                        if k not in S0:
                            raise ConfigError("state0", f"unknown state {k!r}; states: {sorted(S0)}")
                        S0[k] = batched(torch.as_tensor(v, dtype=dtype, device=device), B,
                                        tuple(S0[k].shape[1:]), f"state0.{k}")
                y = self.pack(S0, B).to(dtype)
            disc = {key: S0[key] for key, *_ in self.disc}
            t0 = torch.zeros((), dtype=dtype, device=device)

            # probe evaluation: checks the wiring and finds the signal shapes
            per = self.unpack(y)
            for key, slot, name, *_ in self.disc:
                per[slot][name] = disc[key]
            sig0 = self._probe(t0, per, B)
            p_u = sig0["u"].shape[-1] if sig0["u"].ndim > 1 else 1
            has_e = "e" in sig0
            track, has_est, notes = self._error_sources(sig0)

            # record selection
            full = set(record or [])
            rec_names_state = []
            for key, slot, name, off, shape, size in self.cont + self.disc:
                rec_names_state.append((key, not (size <= RECORD_FULL_MAX or key in full)))
            rec_sig = [k for k, v in sig0.items() if k != "t" and isinstance(v, Tensor) and v.shape[:1] == (B,)
                       and (v[0].numel() <= RECORD_FULL_MAX or k in full)]
            for k in full:
                if k not in S0 and k not in sig0:
                    raise ConfigError("sim.record", f"unknown signal {k!r}; have {sorted(set(S0) | set(sig0))}")
            rec_shapes = {}
            for k in rec_sig:
                shape = tuple(sig0[k].shape)
                if k in ("u_cmd", "u_plant") and held:
                    shape = (B, p_u) if len(shape) > 1 else shape
                dt_k = sig0[k].dtype if sig0[k].is_floating_point() else dtype
                rec_shapes[k] = (shape, dt_k)
            if stream_to is None:
                per_sample = sum(1 if norm else int(np.prod(S0[key].shape[1:])) for key, norm in rec_names_state)
                per_sample += sum(int(np.prod(rec_shapes[k][0][1:])) for k in rec_sig) + 1
                check_record_memory(n_steps // record_every + 1, B, per_sample, record_every)

            rec_state_shapes = {}
            cont_keys = {c[0] for c in self.cont}
            for key, as_norm in rec_names_state:
                shape = (B,) if as_norm else (B,) + tuple(S0[key].shape[1:])
                rec_state_shapes[key + ".norm" if as_norm else key] = \
                    (shape, dtype if key in cont_keys else S0[key].dtype)
            width = sum(math.prod(sh[1:]) for sh, _ in list(rec_shapes.values()) + list(rec_state_shapes.values()))
            k_final = int(math.ceil((1.0 - float(final_window)) * n_steps - 1e-9))
            plan = RunPlan(B=B, dtype=dtype, device=device, method=method, dt=dt, n_steps=n_steps, ns=ns,
                           held=held, L=L, d_steps=d_steps, bound=float(bound), k_final=k_final, has_e=has_e,
                           track=track, has_est=has_est,
                           p_u=p_u, rec_states=rec_names_state, rec_sig=rec_sig, rec_shapes=rec_shapes,
                           rec_state_shapes=rec_state_shapes, record_every=int(record_every),
                           rec_slots=record_slots(kernel_members(B, device, block_size, y.shape[1]), width))
            prog = StepProgram(self, plan)
            carry = prog.initial_carry(y, disc, sig0["u"].reshape(B, p_u).to(dtype))

            # engine: chosen before the loop; the runner compiles (or falls back) on its own
            engine, reason = self._choose_engine(compile, n_steps, B, device)
            runner = make_runner(engine, prog, reason, block_size, device)
            n_rec = n_steps // record_every + 1
            recorder = make_recorder(n_rec, stream_to, stream_chunk)
            cap = int(chunk_steps) if chunk_steps else 20000

            bar = None
            if progress:
                try:
                    from tqdm.auto import tqdm
                    bar = tqdm(total=n_steps, unit="step", desc="simulate", leave=False)
                except Exception:  # pragma: no cover
                    bar = None

            def to_np(v):
                return v.detach().to("cpu", torch.float64).numpy()

            wall = 0.0
            steps_timed = 0
            estimated = False
            k = 0
            R = plan.rec_slots
            calls = 0
            try:
                while k < n_steps:
                    # a call captures at most R record instants (the carry's record slots)
                    i0 = -(-k // record_every)
                    k1 = min((i0 + R) * record_every, k + cap, n_steps)
                    carry, k1, step_s = runner.advance(k, k1, carry)
                    calls += 1
                    if step_s is not None:
                        wall += step_s
                        steps_timed += k1 - k
                        if not estimated and (steps_timed >= 200 or wall > 2.0):
                            estimated = True
                            _say_if_long(wall / steps_timed * (n_steps - k1), runner.engine, wall / steps_timed)
                    n_got = -(-k1 // record_every) - i0  # record instants in [k, k1)
                    if n_got:
                        # copies: the eager step writes the next call's samples into the same slots
                        got = {s: to_np(carry.recs[s][:n_got]).copy() for s in rec_state_shapes}
                        got.update({s: to_np(carry.rec[s][:n_got]).copy() for s in rec_sig})
                        recorder.extend((i0 + np.arange(n_got)) * record_every * dt, got)
                    if bar is not None:
                        bar.update(k1 - k)
                    k = k1
                if bar is not None:
                    bar.close()

                # final point t_N
                yN = carry.y
                discN = prog.discrete(carry)
                per = prog.per_from(yN, discN)
                tN = prog.time(n_steps)
                sigN = self.outputs(tN, per, None)
                if n_steps % record_every == 0:
                    st = {n: to_np(v) for n, v in prog.record_states(yN, discN).items()}
                    st.update({s: to_np(sigN[s]) for s in rec_sig})
                    recorder.append(n_steps * dt, st)
                acc = {n: carry.acc[n] for n in ACC_NAMES}
                prog.accumulate(acc, n_steps, sigN, None, carry.alive, carry.u_prev)

                final_state = {}
                for key, slot, name, *_ in self.cont + self.disc:
                    final_state[key] = per[slot][name].clone()

                meta = {"format_version": FORMAT_VERSION, "dt": dt, "record_every": record_every, "batch": B,
                        "method": method, "T": T,
                        "control_period": control_period, "held": held,
                        "delay_steps": d_steps.cpu().tolist() if delay is not None else None,
                        "engine": runner.engine, "dtype": str(dtype).replace("torch.", ""), "device": str(device)}
                traj = recorder.finish(meta)
            except BaseException:
                recorder.abort()
                raise
            finally:
                runner.close()

        accum = {k: v.detach().cpu().numpy() for k, v in acc.items()}
        accum["T"] = np.array(T)
        accum["dt"] = np.array(dt)
        accum["has_e"] = np.array(has_e)
        accum["has_est"] = np.array(has_est)
        ds = carry.div_step.cpu().numpy()
        dtime = np.where(ds >= 0, ds * dt, np.nan)
        reasons = [REASONS[int(r)] for r in carry.div_reason.cpu().numpy()]
        info = {"n_steps": n_steps, "final_window": float(final_window),
                "steps_per_s": steps_timed / max(wall, 1e-12) if steps_timed else 0.0,
                **runner.info(), "timed_steps": steps_timed, "runner_calls": calls, "record_slots": R,
                "tracking_error": "x - x_m from e + (x - xhat)" if track != "e" else "controller e", "notes": notes}
        return SimResult(traj, accum, ds >= 0, dtime, reasons, final_state, wall, info=info)

    @staticmethod
    def _choose_engine(compile, n_steps: int, B: int, device: torch.device):
        """``("compiled" | "ckernel" | "auto" | "eager", reason)``; warns once when a wanted compilation is
        unavailable."""
        if compile is False:
            return "eager", "compile=False"
        if compile == "c":
            return "ckernel", None
        env = os.environ.get("NEUROADAPT_COMPILE", "").lower()
        if compile == "auto":
            if env in ("0", "false", "no", "off"):
                return "eager", "NEUROADAPT_COMPILE=0"
            if env not in ("1", "true", "yes", "on"):
                # eager at once; times its first steps and compiles in the background when that pays
                # (neuroadapt.sim.runners.AutoRunner)
                return "auto", None
        why = compile_available(device)
        if why is not None:
            warn_once("compile-unavailable:" + why,
                      f"neuroadapt: compiled engine unavailable ({why}); running the eager engine instead")
            return "eager", why
        return "compiled", None
