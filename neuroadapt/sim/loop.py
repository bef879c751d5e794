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
import time as _time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch

from ..errors import BuildError, ConfigError
from .block import Block, Signals, StateDecl, batched
from .integrators import STEPPERS
from .trajectory import Trajectory

Tensor = torch.Tensor

REASONS = {0: "", 1: "non-finite state", 2: "plant state exceeded bound"}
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
                 progress: Optional[bool] = None, state0: Optional[Dict[str, Tensor]] = None) -> SimResult:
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
        progress : bool, optional
            Show a progress bar (default: for runs of more than 10^5 member-steps on a terminal).
        state0 : dict, optional
            Initial states overriding the blocks' ``initial_state`` (same names as :meth:`state_names`).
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
        record_every = int(record_every)
        n_steps = int(round(T / dt))
        if n_steps < 1:
            raise ConfigError("sim.dt", f"dt = {dt} is larger than T = {T}")
        B = int(batch)
        device = torch.device(device)
        step_fn = STEPPERS[method]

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

            def per_from(yv, discv):
                per = self.unpack(yv)
                for key, slot, name, *_ in self.disc:
                    per[slot][name] = discv[key]
                return per

            # probe evaluation: checks the wiring and finds the signal shapes
            per = per_from(y, disc)
            sig0 = self.outputs(t0, per, None)
            p_u = sig0["u"].shape[-1] if sig0["u"].ndim > 1 else 1
            self.derivatives(t0, per, sig0, B)  # raises on a missing derivative
            has_e = "e" in sig0

            # record selection
            full = set(record or [])
            rec_names_state = []
            for key, slot, name, off, shape, size in self.cont + self.disc:
                if size <= RECORD_FULL_MAX or key in full:
                    rec_names_state.append((key, False))
                else:
                    rec_names_state.append((key, True))
            rec_sig = [k for k, v in sig0.items() if k != "t" and isinstance(v, Tensor) and v.shape[:1] == (B,)
                       and (v[0].numel() <= RECORD_FULL_MAX or k in full)]
            for k in full:
                if k not in S0 and k not in sig0:
                    raise ConfigError("record", f"unknown signal {k!r}; have {sorted(set(S0) | set(sig0))}")

            n_rec = n_steps // record_every + 1
            rec_t = np.empty(n_rec)
            rec = {}

            def rec_store(i, tval, perv, sigv):
                rec_t[i] = tval
                for key, as_norm in rec_names_state:
                    slot, name = key.split(".", 1)
                    v = perv[slot][name]
                    if as_norm:
                        v = torch.linalg.vector_norm(v.reshape(B, -1), dim=1)
                        key = key + ".norm"
                    a = v.detach().to("cpu", torch.float64).numpy()
                    if key not in rec:
                        rec[key] = np.empty((n_rec,) + a.shape)
                    rec[key][i] = a
                for k in rec_sig:
                    a = sigv[k].detach().to("cpu", torch.float64).numpy()
                    if k not in rec:
                        rec[k] = np.empty((n_rec,) + a.shape)
                    rec[k][i] = a

            # accumulators (per member)
            z = lambda: torch.zeros(B, dtype=dtype, device=device)  # noqa: E731
            acc = {"sum_e2": z(), "max_e": z(), "sum_e2_final": z(), "max_e_final": z(), "n": z(), "n_final": z(),
                   "sum_u2": z(), "max_u": z(), "tv_u": z(), "n_u": z()}
            k_final = int(math.ceil((1.0 - float(final_window)) * n_steps - 1e-9))
            alive = torch.ones(B, dtype=torch.bool, device=device)
            div_step = torch.full((B,), -1, dtype=torch.long, device=device)
            div_reason = torch.zeros(B, dtype=torch.long, device=device)
            u_hold = sig0["u"].reshape(B, p_u).clone()
            u_prev = u_hold.clone()
            buf = u_hold.unsqueeze(0).repeat(L, 1, 1)  # ring buffer of past commands
            ar = torch.arange(B, device=device)
            bound_t = float(bound)

            def accumulate(k: int, sigv, u_applied, mask):
                m = mask.to(dtype)
                if has_e:
                    e2 = sigv["e"].reshape(B, -1).pow(2).sum(1)
                    en = e2.sqrt()
                    if k >= 1:
                        acc["sum_e2"] += m * e2
                        acc["n"] += m
                        acc["max_e"] = torch.where(mask, torch.maximum(acc["max_e"], en), acc["max_e"])
                        if k >= k_final:
                            acc["sum_e2_final"] += m * e2
                            acc["n_final"] += m
                            acc["max_e_final"] = torch.where(mask, torch.maximum(acc["max_e_final"], en),
                                                             acc["max_e_final"])
                if u_applied is not None:
                    uu = u_applied.reshape(B, -1)
                    acc["sum_u2"] += m * uu.pow(2).sum(1)
                    acc["max_u"] = torch.where(mask, torch.maximum(acc["max_u"], uu.abs().amax(1)), acc["max_u"])
                    acc["n_u"] += m
                    if k >= 1:
                        acc["tv_u"] += m * (uu - acc_state["u_prev"]).abs().sum(1)
                    acc_state["u_prev"] = uu

            acc_state = {"u_prev": u_prev}

            show = progress if progress is not None else False
            bar = None
            if show is None or show:
                try:
                    from tqdm.auto import tqdm
                    bar = tqdm(total=n_steps, unit="step", desc="simulate", leave=False)
                except Exception:  # pragma: no cover
                    bar = None

            tic = _time.perf_counter()
            for k in range(n_steps):
                t = t0 + k * dt
                # --- stage 1 signals at t_k (also used for recording, metrics and exact updates)
                per = per_from(y, disc)
                sig1 = self.outputs(t, per, None)
                sample = (k % ns) == 0
                if held:
                    if sample:
                        u_hold = sig1["u"].reshape(B, p_u)
                    if L > 1:
                        buf[k % L] = u_hold
                        u_now = buf[(k - d_steps) % L, ar]
                    else:
                        u_now = u_hold
                    # the plant (through the actuators) receives the held / delayed command
                    sig1["u_cmd"] = u_now
                    sig1["u_plant"] = u_now
                    for slot, blk in self.blocks.items():
                        if slot.startswith("act"):
                            sig1.update(blk.output(t, per[slot], sig1))
                else:
                    u_now = None
                new_disc = None
                if sample and self.disc:
                    new_disc = {}
                    for slot, blk in self.blocks.items():
                        for name, v in blk.discrete_update(t, per[slot], sig1).items():
                            new_disc[f"{slot}.{name}"] = v

                if k % record_every == 0:
                    rec_store(k // record_every, k * dt, per, sig1)
                accumulate(k, sig1, sig1["u_cmd"], alive)

                first = [True]

                def f(tt, yy):
                    if first[0]:
                        first[0] = False
                        return self.derivatives(tt, per, sig1, B), sig1
                    p2 = per_from(yy, disc)
                    s2 = self.outputs(tt, p2, u_now)
                    return self.derivatives(tt, p2, s2, B), s2

                y_new, _ = step_fn(f, t, y, dt)

                if self.exact_blocks:
                    p_new = self.unpack(y_new)
                    for slot, blk in self.exact_blocks:
                        upd = blk.exact_update(t, dt, p_new[slot], sig1)
                        if upd:
                            for key, s_, name, off, shape, size in self.cont:
                                if s_ == slot and name in upd:
                                    y_new[:, off:off + size] = upd[name].reshape(B, -1)

                # --- divergence guard
                bad = ~torch.isfinite(y_new).all(1)
                reason = torch.where(bad, 1, 0)
                if self._plant_slice is not None:
                    a, b = self._plant_slice
                    over = (y_new[:, a:b].abs() > bound_t).any(1) & ~bad
                    reason = torch.where(over, 2, reason)
                    bad = bad | over
                newly = alive & bad
                if bool(newly.any()):
                    div_step = torch.where(newly, k + 1, div_step)
                    div_reason = torch.where(newly, reason, div_reason)
                    alive = alive & ~bad
                    y = torch.where(alive.unsqueeze(1), y_new, y)
                    if new_disc is not None:
                        for key, v in new_disc.items():
                            m = alive.reshape((B,) + (1,) * (v.ndim - 1))
                            disc[key] = torch.where(m, v, disc[key])
                else:
                    y = torch.where(alive.unsqueeze(1), y_new, y) if not bool(alive.all()) else y_new
                    if new_disc is not None:
                        if bool(alive.all()):
                            disc.update(new_disc)
                        else:
                            for key, v in new_disc.items():
                                m = alive.reshape((B,) + (1,) * (v.ndim - 1))
                                disc[key] = torch.where(m, v, disc[key])
                if bar is not None and (k + 1) % 1000 == 0:
                    bar.update(1000)
            wall = _time.perf_counter() - tic
            if bar is not None:
                bar.close()

            # final point t_N
            per = per_from(y, disc)
            tN = t0 + n_steps * dt
            sigN = self.outputs(tN, per, None)
            if n_steps % record_every == 0:
                rec_store(n_steps // record_every, n_steps * dt, per, sigN)
            accumulate(n_steps, sigN, None, alive)

            final_state = {}
            for key, slot, name, *_ in self.cont + self.disc:
                final_state[key] = per[slot][name].clone()

        accum = {k: v.detach().cpu().numpy() for k, v in acc.items()}
        accum["T"] = np.array(T)
        accum["dt"] = np.array(dt)
        accum["has_e"] = np.array(has_e)
        ds = div_step.cpu().numpy()
        dtime = np.where(ds >= 0, ds * dt, np.nan)
        reasons = [REASONS[int(r)] for r in div_reason.cpu().numpy()]
        meta = {"dt": dt, "record_every": record_every, "batch": B, "method": method, "T": T,
                "control_period": control_period, "held": held,
                "delay_steps": d_steps.cpu().tolist() if delay is not None else None}
        traj = Trajectory(rec_t, rec, meta)
        return SimResult(traj, accum, ds >= 0, dtime, reasons, final_state, wall,
                         info={"n_steps": n_steps, "steps_per_s": n_steps / max(wall, 1e-12)})
