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

import math
import os
import time as _time
import types
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch

from ..errors import BuildError, ConfigError
from .block import Block, Signals, StateDecl, batched
from .engine import ACC_NAMES, REASONS, RunPlan, StepProgram, compile_available, compiled_runner, warn_once
from .integrators import STEPPERS
from .recorder import make_recorder
from .trajectory import Trajectory

Tensor = torch.Tensor
#: Per-member states larger than this are recorded as their Frobenius norm unless asked for by name.
RECORD_FULL_MAX = 16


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
    """

    def __init__(self, plant: Block, controller: Block, reference=None, ref_model: Optional[Block] = None,
                 observer: Optional[Block] = None, actuators: Optional[Sequence[Block] | Block] = None):
        if actuators is None:
            actuators = []
        elif isinstance(actuators, Block):
            actuators = [actuators]
        self.plant = plant
        self.controller = controller
        self.reference = reference
        self.ref_model = ref_model
        self.observer = observer
        self.actuators = list(actuators)
        self.blocks: Dict[str, Block] = {}
        if ref_model is not None:
            self.blocks["ref"] = ref_model
        self.blocks["plant"] = plant
        if observer is not None:
            self.blocks["obs"] = observer
        self.blocks["ctrl"] = controller
        for i, a in enumerate(self.actuators):
            self.blocks[f"act{i}" if len(self.actuators) > 1 else "act"] = a
        for slot, blk in self.blocks.items():
            if not isinstance(blk, Block):
                raise BuildError(f"{slot}: expected a neuroadapt Block, got {type(blk).__name__}")
            blk.slot = slot
        for blk in self.blocks.values():
            blk.bind(self)
        self._layout()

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
    def simulate(self, T: float, dt: float, batch: int = 1, method: str = "rk4",
                 control_period: Optional[float] = None, delay=None, bound: float = 1e8,
                 record_every: int = 1, record: Optional[Sequence[str]] = None,
                 final_window: float = 0.2, dtype: torch.dtype = torch.float64, device="cpu",
                 progress: Optional[bool] = None, state0: Optional[Dict[str, Tensor]] = None, *,
                 compile="auto", stream_to: Optional[str] = None, stream_chunk: int = 256,
                 chunk_steps: Optional[int] = None, block_size: Optional[int] = None) -> SimResult:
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
        compile : {"auto", True, False}
            Engine.  ``False``: the eager engine (a Python loop over steps).  ``True``: the compiled
            engine (:mod:`neuroadapt.sim.engine`: the step traced once and run in chunks under
            ``torch.compile``).  ``"auto"`` (default): compiled when the run is long enough for the
            compilation to pay (an estimated eager time above ``NEUROADAPT_COMPILE_MIN_S``, 20 s by
            default; ``NEUROADAPT_COMPILE=1`` compiles every run, ``=0`` none).  When compilation
            is unavailable or fails the eager engine runs instead, with one warning; both engines
            give the same result to rounding.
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
        if method not in STEPPERS:
            raise ConfigError("sim.method", f"must be one of {sorted(STEPPERS)}, got {method!r}")
        T = float(T)
        dt = float(dt)
        if not (dt > 0 and math.isfinite(dt)):
            raise ConfigError("sim.dt", f"must be > 0, got {dt!r}")
        if not (T > 0 and math.isfinite(T)):
            raise ConfigError("sim.T", f"must be > 0, got {T!r}")
        if int(record_every) < 1:
            raise ConfigError("sim.record_every", f"must be >= 1, got {record_every!r}")
        if dtype not in (torch.float64, torch.float32):
            raise ConfigError("sim.dtype", f"must be torch.float64 or torch.float32, got {dtype!r}")
        if compile not in ("auto", True, False):
            raise ConfigError("sim.compile", f"must be 'auto', True or False, got {compile!r}")
        if block_size is not None and (isinstance(block_size, bool) or not isinstance(block_size, int)
                                       or block_size < 0):
            raise ConfigError("sim.block_size", f"must be an integer >= 0, got {block_size!r}")
        record_every = int(record_every)
        n_steps = int(round(T / dt))
        if n_steps < 1:
            raise ConfigError("sim.dt", f"dt = {dt} is larger than T = {T}")
        B = int(batch)
        if B < 1:
            raise ConfigError("sim.batch", f"must be >= 1, got {batch!r}")
        device = torch.device(device)
        if device.type == "cuda" and device.index is None and torch.cuda.is_available():
            device = torch.device("cuda", torch.cuda.current_device())

        # sampling / delay
        held = control_period is not None or delay is not None
        ns = 1
        if control_period is not None:
            ratio = float(control_period) / dt
            ns = int(round(ratio))
            if ns < 1 or abs(ratio - ns) > 1e-6 * max(1.0, ratio):
                raise ConfigError("sim.control_period",
                                  f"must be a positive integer multiple of dt = {dt}, got {control_period!r}")
        if delay is not None:
            dly = torch.as_tensor(delay, dtype=torch.float64).reshape(-1)
            if dly.numel() == 1:
                dly = dly.expand(B)
            if dly.numel() != B:
                raise ConfigError("sim.delay", f"expected a scalar or {B} delays, got {dly.numel()}")
            if (dly < 0).any() or not torch.isfinite(dly).all():
                raise ConfigError("sim.delay", f"delays must be finite and >= 0, got {dly.tolist()}")
            d_steps = torch.round(dly / dt).long().to(device)
        else:
            d_steps = torch.zeros(B, dtype=torch.long, device=device)
        L = int(d_steps.max().item()) + 1

        changes = self._cast_blocks(device, dtype)
        try:
            return self._run(T, dt, B, method, ns, held, d_steps, L, bound, record_every, record, final_window,
                             dtype, device, progress, state0, compile, stream_to, stream_chunk, chunk_steps,
                             n_steps, control_period, delay, block_size)
        finally:
            self._restore(changes)

    def _cast_blocks(self, device: torch.device, dtype: torch.dtype) -> list:
        """Move every tensor the blocks hold (buffers and plain attributes, laws and terms included)
        to ``device`` and, for float32 runs, float64 tensors to float32.  Returns what to restore."""
        changes: list = []
        seen: set = set()

        def conv(v):
            nv = v
            if v.device != device:
                nv = nv.to(device)
            if dtype == torch.float32 and v.dtype == torch.float64:
                nv = nv.to(torch.float32)
            if nv is not v and isinstance(v, torch.nn.Parameter):
                nv = torch.nn.Parameter(nv, requires_grad=v.requires_grad)
            return nv

        skip = (type, types.FunctionType, types.MethodType, types.ModuleType, types.BuiltinFunctionType,
                str, bytes, int, float, complex, bool, torch.dtype, torch.device)

        def walk(obj, depth):
            if depth > 8 or id(obj) in seen or isinstance(obj, skip):
                return
            seen.add(id(obj))
            if isinstance(obj, dict):
                items, setter = list(obj.items()), obj.__setitem__
            elif isinstance(obj, list):
                items, setter = list(enumerate(obj)), obj.__setitem__
            elif hasattr(obj, "__dict__"):
                d = vars(obj)
                items, setter = list(d.items()), d.__setitem__
            else:
                return
            for key, v in items:
                if isinstance(v, torch.Tensor):
                    nv = conv(v)
                    if nv is not v:
                        changes.append((setter, key, v))
                        setter(key, nv)
                else:
                    walk(v, depth + 1)

        for blk in list(self.blocks.values()) + ([self.reference] if self.reference is not None else []):
            walk(blk, 0)
        return changes

    @staticmethod
    def _restore(changes: list) -> None:
        for setter, key, v in reversed(changes):
            setter(key, v)

    def _run(self, T, dt, B, method, ns, held, d_steps, L, bound, record_every, record, final_window,
             dtype, device, progress, state0, compile, stream_to, stream_chunk, chunk_steps, n_steps,
             control_period, delay, block_size=None) -> SimResult:
        with torch.no_grad():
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
            sig0 = self.outputs(t0, per, None)
            p_u = sig0["u"].shape[-1] if sig0["u"].ndim > 1 else 1
            self.derivatives(t0, per, sig0, B)  # raises on a missing derivative
            has_e = "e" in sig0

            # record selection
            full = set(record or [])
            rec_names_state = []
            for key, slot, name, off, shape, size in self.cont + self.disc:
                rec_names_state.append((key, not (size <= RECORD_FULL_MAX or key in full)))
            rec_sig = [k for k, v in sig0.items() if k != "t" and isinstance(v, Tensor) and v.shape[:1] == (B,)
                       and (v[0].numel() <= RECORD_FULL_MAX or k in full)]
            for k in full:
                if k not in S0 and k not in sig0:
                    raise ConfigError("record", f"unknown signal {k!r}; have {sorted(set(S0) | set(sig0))}")
            rec_shapes = {}
            for k in rec_sig:
                shape = tuple(sig0[k].shape)
                if k in ("u_cmd", "u_plant") and held:
                    shape = (B, p_u) if len(shape) > 1 else shape
                dt_k = sig0[k].dtype if sig0[k].is_floating_point() else dtype
                rec_shapes[k] = (shape, dt_k)

            k_final = int(math.ceil((1.0 - float(final_window)) * n_steps - 1e-9))
            plan = RunPlan(B=B, dtype=dtype, device=device, method=method, dt=dt, n_steps=n_steps, ns=ns,
                           held=held, L=L, d_steps=d_steps, bound=float(bound), k_final=k_final, has_e=has_e,
                           p_u=p_u, rec_states=rec_names_state, rec_sig=rec_sig, rec_shapes=rec_shapes)
            prog = StepProgram(self, plan)
            carry = prog.initial_carry(y, disc, sig0["u"].reshape(B, p_u).to(dtype))

            # engine
            engine, reason = self._choose_engine(compile, n_steps, B, device)
            runner = None
            layout = None
            compile_s = 0.0
            n_rec = n_steps // record_every + 1
            recorder = make_recorder(n_rec, stream_to, stream_chunk)
            cap = int(chunk_steps) if chunk_steps else 20000
            if cap < 1:
                raise ConfigError("sim.chunk_steps", f"must be >= 1, got {chunk_steps!r}")

            def eager_run(k0, k1, c):
                for k in range(k0, k1):
                    c = prog.step(k, k0, c)
                return c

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
            k = 0
            try:
                while k < n_steps:
                    k1 = min((k // record_every + 1) * record_every, k + cap, n_steps)
                    rec_now = k % record_every == 0
                    if rec_now:
                        st = prog.record_states(carry["y"], {key: carry["disc/" + key] for key in prog.disc_keys})
                        st = {n: to_np(v) for n, v in st.items()}
                    if engine == "compiled" and runner is None:
                        tic = _time.perf_counter()
                        try:
                            runner, layout = compiled_runner(prog, carry, block_size)
                            k1 = k + 1  # the first call compiles: one step, so its time is the compile time
                            carry = runner(k, k1, carry)
                            if device.type == "cuda":
                                torch.cuda.synchronize(device)
                        except Exception as exc:  # compilation unavailable or failed: eager, one warning
                            if runner is not None:
                                runner.close()
                            runner = None
                            layout = None
                            engine = "eager"
                            reason = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0][:300]}" \
                                if str(exc).strip() else type(exc).__name__
                            warn_once("compile-failed:" + reason,
                                      f"neuroadapt: compiled engine unavailable ({reason}); running the eager "
                                      f"engine instead (same results, slower)")
                            compile_s += _time.perf_counter() - tic
                            continue
                        compile_s += _time.perf_counter() - tic
                    else:
                        tic = _time.perf_counter()
                        carry = runner(k, k1, carry) if runner is not None else eager_run(k, k1, carry)
                        if device.type == "cuda":
                            torch.cuda.synchronize(device)
                        wall += _time.perf_counter() - tic
                        steps_timed += k1 - k
                    if rec_now:
                        st.update({s: to_np(carry["rec/" + s]) for s in rec_sig})
                        recorder.append(k * dt, st)
                    if bar is not None:
                        bar.update(k1 - k)
                    k = k1
                if bar is not None:
                    bar.close()

                # final point t_N
                yN = carry["y"]
                discN = {key: carry["disc/" + key] for key in prog.disc_keys}
                per = prog.per_from(yN, discN)
                tN = prog.time(n_steps)
                sigN = self.outputs(tN, per, None)
                if n_steps % record_every == 0:
                    st = {n: to_np(v) for n, v in prog.record_states(yN, discN).items()}
                    st.update({s: to_np(sigN[s]) for s in rec_sig})
                    recorder.append(n_steps * dt, st)
                acc = {n: carry["acc/" + n] for n in ACC_NAMES}
                prog.accumulate(acc, n_steps, sigN, None, carry["alive"], carry["u_prev"])

                final_state = {}
                for key, slot, name, *_ in self.cont + self.disc:
                    final_state[key] = per[slot][name].clone()

                meta = {"dt": dt, "record_every": record_every, "batch": B, "method": method, "T": T,
                        "control_period": control_period, "held": held,
                        "delay_steps": d_steps.cpu().tolist() if delay is not None else None,
                        "engine": engine, "dtype": str(dtype).replace("torch.", ""), "device": str(device)}
                traj = recorder.finish(meta)
            except BaseException:
                recorder.abort()
                raise
            finally:
                if runner is not None:
                    runner.close()

        accum = {k: v.detach().cpu().numpy() for k, v in acc.items()}
        accum["T"] = np.array(T)
        accum["dt"] = np.array(dt)
        accum["has_e"] = np.array(has_e)
        ds = carry["div_step"].cpu().numpy()
        dtime = np.where(ds >= 0, ds * dt, np.nan)
        reasons = [REASONS[int(r)] for r in carry["div_reason"].cpu().numpy()]
        info = {"n_steps": n_steps, "steps_per_s": steps_timed / max(wall, 1e-12) if steps_timed else 0.0,
                "engine": engine, "compile_s": compile_s, "fallback": reason if engine == "eager" else None,
                "timed_steps": steps_timed}
        if runner is not None:
            info["compile_cache"] = runner.cached  # "memory", "disk" or None (compiled in this run)
            info["trace_s"] = runner.trace_s
            info.update(layout or {})
        return SimResult(traj, accum, ds >= 0, dtime, reasons, final_state, wall, info=info)

    @staticmethod
    def _choose_engine(compile, n_steps: int, B: int, device: torch.device):
        """``("compiled" | "eager", reason)``; warns once when a wanted compilation is unavailable."""
        if compile is False:
            return "eager", "compile=False"
        env = os.environ.get("NEUROADAPT_COMPILE", "").lower()
        if compile == "auto":
            if env in ("0", "false", "no", "off"):
                return "eager", "NEUROADAPT_COMPILE=0"
            if env not in ("1", "true", "yes", "on"):
                min_s = float(os.environ.get("NEUROADAPT_COMPILE_MIN_S", "20"))
                est = n_steps * (1e-3 + 3e-6 * B) if device.type == "cpu" else n_steps * 1e-3
                if est < min_s:
                    return "eager", f"short run (estimated eager time {est:.3g} s < {min_s:g} s)"
        why = compile_available(device)
        if why is not None:
            warn_once("compile-unavailable:" + why,
                      f"neuroadapt: compiled engine unavailable ({why}); running the eager engine instead")
            return "eager", why
        return "compiled", None
