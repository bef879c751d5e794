"""python-control both ways.

* :func:`state_space_matrices` (used by :meth:`neuroadapt.plants.LinearPlant.from_ss`): ``(A, B, C, D)``
  of a python-control or scipy continuous-time LTI object;
* :class:`NlsysPlant`: a ``control.nlsys`` (:class:`control.NonlinearIOSystem`) as a plant of the loop;
* :func:`plant_to_nlsys`: a neuroadapt plant as a ``control.nlsys``, to simulate with
  :func:`control.input_output_response`, linearise with :func:`control.linearize` or interconnect;
* :func:`to_timeresponse` (used by :meth:`neuroadapt.Trajectory.to_timeresponse`): a recorded run as
  :class:`control.TimeResponseData`, batch members as traces.

python-control works on one system at a time with numpy arrays; the adapters convert at the boundary.
An :class:`NlsysPlant` evaluates the user's numpy functions member by member (the cost of reusing code
written for python-control), and the compiled engine cannot trace them: a loop with one runs eagerly.
"""
from __future__ import annotations

from typing import Optional, Sequence, Tuple, Union

import numpy as np
import torch

from ..errors import BuildError, ConfigError
from ..plants.base import Plant

Tensor = torch.Tensor


# ============================================================================ state space in
def state_space_matrices(sys) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C, D)`` of a continuous-time LTI system.

    Parameters
    ----------
    sys : control.StateSpace, control.TransferFunction, scipy.signal.StateSpace or scipy.signal.lti
        A transfer function is realised with ``control.ss`` (python-control) or ``to_ss()`` (scipy).

    Returns
    -------
    A (n, n), B (n, m), C (q, n), D (q, m) : ndarray of float

    Raises
    ------
    ConfigError
        ``sys``: a discrete-time system, or not an LTI object.
    """
    import control
    import scipy.signal

    if isinstance(sys, control.LTI):
        if not sys.isctime():
            raise ConfigError("sys", f"a discrete-time system (dt = {sys.dt!r}) cannot be a continuous plant")
        ss = sys if isinstance(sys, control.StateSpace) else control.ss(sys)
    elif isinstance(sys, scipy.signal.dlti):
        raise ConfigError("sys", f"a discrete-time scipy system (dt = {sys.dt!r}) cannot be a continuous plant")
    elif isinstance(sys, scipy.signal.lti):
        ss = sys.to_ss()
    else:
        raise ConfigError("sys", f"expected a python-control or scipy.signal LTI system, got {type(sys).__name__}")
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (ss.A, ss.B, ss.C, ss.D))
    if A.size == 0:
        raise ConfigError("sys", "a static gain (no states) is not a plant")
    return A, B, C, D


# ============================================================================ nlsys -> plant
class NlsysPlant(Plant):
    """A python-control ``nlsys`` as a plant: ``dx/dt = updfcn(t, x, u, params)``, ``y = outfcn(t, x, u, params)``.

    Parameters
    ----------
    sys : control.NonlinearIOSystem
        Continuous-time system (``control.nlsys(updfcn, outfcn, states=n, inputs=m, outputs=q)``).
    x0 : (n,) or (B, n), optional
        Initial state (zeros).
    params : dict, optional
        Parameters passed to ``updfcn`` and ``outfcn`` (the system's own ``params`` by default).

    Notes
    -----
    The loop reads ``y`` before the controller computes ``u``; an output that depends on ``u``
    (checked once here, by evaluating ``outfcn`` at ``x0`` with ``u = 0`` and ``u = 1``) is refused
    when the loop is built, as for :class:`~neuroadapt.plants.LinearPlant` with ``D ≠ 0``;
    :meth:`measure` gives the full output.  The nominal model (:meth:`linearize`) is
    :func:`control.linearize` at the requested point.
    """

    def __init__(self, sys, x0=None, params: Optional[dict] = None):
        import control

        if not isinstance(sys, control.NonlinearIOSystem):
            raise ConfigError("sys", f"expected a control.NonlinearIOSystem (control.nlsys), got {type(sys).__name__}")
        if not sys.isctime():
            raise ConfigError("sys", f"a discrete-time system (dt = {sys.dt!r}) cannot be a continuous plant")
        if sys.nstates < 1:
            raise ConfigError("sys", "a system without states is not a plant")
        self.n_states, self.n_inputs, self.n_outputs = int(sys.nstates), int(sys.ninputs), int(sys.noutputs)
        super().__init__(x0)
        self.sys = sys
        self.params = dict(sys.params if params is None else params)
        x = self.x0.reshape(-1, self.n_states)[0].numpy()
        y0 = self._out(0.0, x, np.zeros(self.n_inputs))
        y1 = self._out(0.0, x, np.ones(self.n_inputs))
        self.feedthrough = not np.allclose(y0, y1, rtol=0.0, atol=0.0)

    def _out(self, t, x, u):
        return np.asarray(self.sys.output(t, x, u, self.params), dtype=float).reshape(self.n_outputs)

    def _members(self, fn, t: Tensor, x: Tensor, u: Optional[Tensor], size: int) -> Tensor:
        tt = float(t)
        xs = x.detach().cpu().double().numpy()
        us = np.zeros((xs.shape[0], self.n_inputs)) if u is None else \
            np.broadcast_to(u.detach().cpu().double().numpy(), (xs.shape[0], self.n_inputs))
        out = np.stack([np.asarray(fn(tt, xs[b], us[b]), dtype=float).reshape(size) for b in range(xs.shape[0])])
        return torch.as_tensor(out, dtype=x.dtype, device=x.device)

    def f(self, t, x, u):
        return self._members(lambda tt, xb, ub: self.sys.dynamics(tt, xb, ub, self.params), t, x, u, self.n_states)

    def h(self, t, x):
        return self._members(self._out, t, x, None, self.n_outputs)

    def measure(self, t, x, u):
        return self._members(self._out, t, x, u, self.n_outputs)

    def bind(self, loop):
        if self.feedthrough:
            raise BuildError(f"plant: the output function of {self.sys.name!r} depends on u (direct feedthrough); "
                             f"the loop evaluates the plant output before the controller computes u")

    def linearize(self, x0=None, u0=None, t: float = 0.0):
        import control

        x0 = np.zeros(self.n_states) if x0 is None else np.asarray(x0, dtype=float)
        u0 = np.zeros(self.n_inputs) if u0 is None else np.asarray(u0, dtype=float)
        lin = control.linearize(self.sys, x0, u0, t=t, params=self.params)
        dt = self.x0.dtype
        return torch.as_tensor(np.asarray(lin.A), dtype=dt), torch.as_tensor(np.asarray(lin.B), dtype=dt)

    def describe(self):
        return {"sys": self.sys.name, "params": self.params, "x0": self.x0.tolist()}


# ============================================================================ plant -> nlsys
def plant_to_nlsys(plant: Plant, name: Optional[str] = None, member: int = 0):
    """A neuroadapt plant as a python-control ``nlsys``.

    ``updfcn(t, x, u, params) = plant.f(t, x, u)`` and ``outfcn(t, x, u, params) = plant.measure(t, x, u)``
    (``C x + D u`` for a :class:`~neuroadapt.plants.LinearPlant`), evaluated in the plant's dtype
    for one member.

    Parameters
    ----------
    plant : Plant
    name : str, optional
        System name (the plant's class name).
    member : int
        Batch member whose parameters are used when the plant holds per-member parameters that
        broadcast a single state to several members.

    Returns
    -------
    control.NonlinearIOSystem
        ``states = n``, ``inputs = m``, ``outputs = q`` with python-control's default labels
        ``x[i]``, ``u[i]``, ``y[i]``; the plant's initial state (member ``member``) as ``params['x0']``.
    """
    import control

    if not isinstance(plant, Plant):
        raise ConfigError("plant", f"expected a neuroadapt Plant, got {type(plant).__name__}")
    n, m = int(plant.n_states), int(plant.n_inputs)
    dtype = plant.x0.dtype
    x0 = plant.x0.reshape(-1, n)

    def call(fn, t, x, u):
        xt = torch.as_tensor(np.asarray(x, dtype=float).reshape(1, n), dtype=dtype)
        ut = torch.as_tensor(np.asarray(u, dtype=float).reshape(1, m), dtype=dtype)
        with torch.no_grad():
            out = fn(torch.as_tensor(float(t), dtype=dtype), xt, ut)
        if out.shape[0] > 1 and not 0 <= member < out.shape[0]:
            raise ConfigError("member", f"must be in [0, {out.shape[0]}), got {member!r}")
        return out[member if out.shape[0] > 1 else 0].double().numpy()

    q = int(call(plant.measure, 0.0, np.zeros(n), np.zeros(m)).size)
    return control.nlsys(lambda t, x, u, params: call(plant.f, t, x, u),
                         lambda t, x, u, params: call(plant.measure, t, x, u),
                         states=n, inputs=m, outputs=q, name=name or type(plant).__name__,
                         params={"x0": x0[min(member, x0.shape[0] - 1)].double().numpy()})


# ============================================================================ trajectory out
Names = Union[str, Sequence[str], None]


def _stack(traj, names: Names):
    """``(k, B, N)`` array of the named signals' components and their labels ``name[i]``."""
    if names is None:
        return None, None
    names = [names] if isinstance(names, str) else list(names)
    parts, labels = [], []
    for nm in names:
        a = np.asarray(traj[nm], dtype=float)
        a = a.reshape(a.shape[0], a.shape[1], -1)
        parts.append(np.transpose(a, (2, 1, 0)))
        labels += [f"{nm}[{i}]" for i in range(a.shape[2])] if a.shape[2] > 1 else [nm]
    return np.concatenate(parts, axis=0), labels


def to_timeresponse(traj, outputs: Names = "y", states: Names = "plant.x", inputs: Names = "u_plant",
                    title: Optional[str] = None):
    """A recorded trajectory as :class:`control.TimeResponseData`, one trace per batch member.

    Parameters
    ----------
    traj : Trajectory
    outputs, states, inputs : str or sequence of str or None
        Recorded signal names stacked as the response's outputs, states and inputs (``None``: omitted;
        ``outputs`` is required by python-control).  Components are labelled ``name[i]``; a signal
        with one component keeps its name.

    Returns
    -------
    control.TimeResponseData
        ``time`` (N,), ``outputs`` (q, B, N), ``states`` (n, B, N), ``inputs`` (m, B, N), trace labels
        ``member 0`` … ``member B−1``; ``plot()`` and ``to_pandas()`` work as for python-control's own
        responses.
    """
    import control

    if outputs is None:
        raise ConfigError("outputs", "python-control's TimeResponseData needs outputs; name at least one signal")
    y, ylab = _stack(traj, outputs)
    x, xlab = _stack(traj, states)
    u, ulab = _stack(traj, inputs)
    B = y.shape[1]
    return control.TimeResponseData(np.asarray(traj.t, dtype=float), y, x, u, output_labels=ylab, state_labels=xlab,
                                    input_labels=ulab, multi_trace=True, trace_labels=[f"member {b}" for b in range(B)],
                                    title=title, sysname=traj.meta.get("name"), return_x=x is not None)
