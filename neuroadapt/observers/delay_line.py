"""Tapped-delay line of past outputs and inputs, the network input of delayed-measurement schemes."""
from __future__ import annotations

from typing import Optional, Sequence

import torch

from .._validate import positive
from ..errors import BuildError, ConfigError
from ..registry import register
from ..sim.block import StateDecl
from .base import Observer

Tensor = torch.Tensor


@register("observer", "tapped_delay")
class TappedDelayLine(Observer):
    """Tapped-delay line ``ζ = [1, ȳ, ū]`` of past outputs and inputs at period ``T_d``.

    hoseini_farrokhi_nn_output_feedback.md eq. 16::

        ȳ = [y(t), y(t − T_d), …, y(t − (n_y − 1) T_d)],     ū = [u(t − T_d), …, u(t − n_u T_d)]

    The past samples are discrete states, shifted every ``T_d`` at the loop's sample instants
    (``T_d`` must be a multiple of the control period; without a control period the loop updates
    discrete states every step, so of ``dt``).  The first output tap is the current ``y(t)``;
    only past inputs enter, so the controller that reads ζ has no algebraic loop.  The formula holds
    at the tap instants ``t = k T_d``; in between, the past taps hold the samples of the last tap
    instant (a controller sampling faster than ``T_d`` reads the current ``y(t)`` and those).
    For Hoseini & Farrokhi ``n_y = n_1``, ``n_u = n_1 − r``, ``N = 2 n_1 − r + 1``.

    Parameters
    ----------
    n_y : int
        Output taps including the current one (≥ 1).
    n_u : int
        Past-input taps (≥ 0).
    T_d : float
        Tap spacing (s).
    bias : bool
        Lead with a constant 1.
    outputs : sequence of int, optional
        Which entries of ``y`` are tapped (all by default).
    fill : {"zeros", "initial"}
        Past taps before the first samples: zeros, or the first measured ``y`` (inputs stay zero).
    signal : str
        Name of the signal written (``"zeta"``).
    input_signal, output_signal : str
        See :class:`Observer`; ``input_signal`` defaults to ``"u_cmd"``, the command the plant's
        zero-order hold receives.

    Writes ``zeta`` ``(B, N)``, ``N = bias + n_y·q + n_u·p``; it writes no ``xhat``, so with it alone
    a controller still reads ``x`` (combine with a state observer in an :class:`ObserverBank`).
    States (discrete): ``y_past`` ``(n_y − 1, q)``, ``u_past`` ``(n_u, p)``, ``t_next`` ``(1,)``.
    """

    def __init__(self, n_y: int, n_u: int, T_d: float, bias: bool = True, outputs: Optional[Sequence[int]] = None,
                 fill: str = "zeros", signal: str = "zeta", input_signal: str = "u_cmd", output_signal: str = "y"):
        super().__init__(input_signal, output_signal)
        if int(n_y) < 1:
            raise ConfigError("observer.n_y", f"must be >= 1 (the current output), got {n_y!r}")
        if int(n_u) < 0:
            raise ConfigError("observer.n_u", f"must be >= 0, got {n_u!r}")
        if fill not in ("zeros", "initial"):
            raise ConfigError("observer.fill", f"must be 'zeros' or 'initial', got {fill!r}")
        self.n_y, self.n_u = int(n_y), int(n_u)
        self.T_d = positive(T_d, "observer.T_d")
        self.bias = bool(bias)
        self.outputs = None if outputs is None else [int(i) for i in outputs]
        self.fill = fill
        self.signal = signal

    def bind(self, loop):
        plant = loop.plant
        q_all = plant.n_outputs if plant.n_outputs is not None else plant.n_states
        if self.outputs is not None and any(i < 0 or i >= q_all for i in self.outputs):
            raise BuildError(f"observer.outputs {self.outputs} outside the plant's {q_all} outputs")
        self.q = q_all if self.outputs is None else len(self.outputs)
        self.p = plant.n_inputs
        self.N = int(self.bias) + self.n_y * self.q + self.n_u * self.p

    def state_decl(self):
        return {"y_past": StateDecl((self.n_y - 1, self.q), "discrete"),
                "u_past": StateDecl((self.n_u, self.p), "discrete"),
                "t_next": StateDecl((1,), "discrete"),
                "started": StateDecl((1,), "discrete")}

    def initial_state(self, batch, dtype, device):
        z = lambda *s: torch.zeros(*s, dtype=dtype, device=device)  # noqa: E731
        return {"y_past": z(self.n_y - 1, self.q), "u_past": z(self.n_u, self.p), "t_next": z(1), "started": z(1)}

    def _ysel(self, sig):
        y = self._y(sig)
        return y if self.outputs is None else y[:, self.outputs]

    def output(self, t, s, sig):
        y = self._ysel(sig)
        B = y.shape[0]
        parts = []
        if self.bias:
            parts.append(torch.ones(B, 1, dtype=y.dtype, device=y.device))
        parts.append(y)
        if self.n_y > 1:
            parts.append(s["y_past"].reshape(B, -1))
        if self.n_u > 0:
            parts.append(s["u_past"].reshape(B, -1))
        return {self.signal: torch.cat(parts, dim=1)}

    def discrete_update(self, t, s, sig):
        y = self._ysel(sig)
        u = self._u(sig)
        B = y.shape[0]
        if u.shape[1] != self.p:
            raise BuildError(f"observer.input_signal {self.input_signal!r} has {u.shape[1]} entries, the plant "
                             f"{self.p} inputs")
        fire = (t >= s["t_next"][:, 0] - 1e-9 * self.T_d).reshape(B, 1, 1)
        yp, up = s["y_past"], s["u_past"]
        if self.fill == "initial" and self.n_y > 1:
            first = (s["started"][:, 0] == 0).reshape(B, 1, 1)
            yp = torch.where(first, y.unsqueeze(1).expand(B, self.n_y - 1, self.q), yp)
        if self.n_y > 1:
            y_new = torch.cat([y.unsqueeze(1), yp[:, :-1]], dim=1)
            yp = torch.where(fire, y_new, s["y_past"] if self.fill == "zeros" else yp)
        if self.n_u > 0:
            u_new = torch.cat([u.unsqueeze(1), up[:, :-1]], dim=1)
            up = torch.where(fire, u_new, up)
        f1 = fire.reshape(B, 1)
        t_next = torch.where(f1, s["t_next"] + self.T_d, s["t_next"])
        return {"y_past": yp, "u_past": up, "t_next": t_next, "started": torch.ones_like(s["started"])}
