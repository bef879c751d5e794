"""Reference commands with analytic time derivatives, for controllers that need ``r, ṙ, …, r^{(k)}``.

The feedback-linearising and direct adaptive fuzzy controllers
(:mod:`neuroadapt.controllers.direct_adaptive_fuzzy`) need each reference ``r_i`` and its
derivatives up to the relative degree ``r_i^{(r_i)}`` (ordonez_passino_mimo_fuzzy.md §1,
"Reference").  A command here is an ordinary ``r(t) -> (1, p)`` callable of
:mod:`neuroadapt.reference` and also has ``derivatives(t, order) -> (1, p, order + 1)``.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
from torch.utils._python_dispatch import is_in_torch_dispatch_mode

from .._validate import as_tensor
from ..errors import ConfigError
from ..registry import register
from .commands import Command

Tensor = torch.Tensor


@register("reference", "analytic_sines")
class AnalyticSines(Command):
    """Per-channel sinusoids ``r_i(t) = c_i + a_i sin(ω_i t + φ_i)`` with exact derivatives.

    ``r_i^{(k)}(t) = a_i ω_iᵏ sin(ω_i t + φ_i + kπ/2)`` for ``k ≥ 1``.

    Parameters
    ----------
    amplitude : float or (p,)
        ``a_i`` (units of the output).
    omega : float or (p,)
        ``ω_i`` in rad/s.
    phase : float or (p,)
        ``φ_i`` in rad (``π/2`` turns a sine into a cosine).
    offset : float or (p,)
        ``c_i``.
    channels : int
        ``p`` when every argument is a scalar.
    """

    def __init__(self, amplitude=1.0, omega=1.0, phase=0.0, offset=0.0, channels: int = 1):
        vals = [as_tensor(v, f"reference.{n}").reshape(-1) for n, v in
                (("amplitude", amplitude), ("omega", omega), ("phase", phase), ("offset", offset))]
        p = max(int(channels), *(v.numel() for v in vals))
        for name, v in zip(("amplitude", "omega", "phase", "offset"), vals):
            if v.numel() not in (1, p):
                raise ConfigError(f"reference.{name}", f"expected a scalar or {p} values, got {v.tolist()}")
        a, w, ph, c = (v.expand(p).clone().reshape(1, p) for v in vals)
        super().__init__(a, p)
        self.omega_, self.phase_, self.offset_ = w, ph, c
        self._cache = {}
        self._memo = None

    def derivatives(self, t: Tensor, order: int) -> Tensor:
        """``[r, ṙ, …, r^{(order)}]`` per channel: ``(1, p, order + 1)``."""
        t = torch.as_tensor(t, dtype=torch.float64) if not torch.is_tensor(t) else t
        # the loop asks for r(t) and the controller for its derivatives at the same instant: computed once
        # when eager; a step being recorded (a dispatch mode active) computes both, the value of t being
        # the step's input, not a number to compare
        memo_on = t.ndim == 0 and not is_in_torch_dispatch_mode()
        if memo_on:
            memo = self._memo
            tv = float(t)
            if memo is not None and memo[0] == tv and memo[1] >= order and memo[2].dtype == t.dtype:
                return memo[2][..., :order + 1]
        key = (t.dtype, t.device)
        if key not in self._cache:
            self._cache[key] = tuple(v.to(dtype=t.dtype, device=t.device) for v in
                                     (self.amplitude, self.omega_, self.phase_, self.offset_))
        a, w, ph, c = self._cache[key]
        arg = w * t + ph
        sn, cs = torch.sin(arg), torch.cos(arg)
        cyc = (sn, cs, -sn, -cs)
        out = [c + a * sn]
        wk = a
        for k in range(1, int(order) + 1):
            wk = wk * w
            out.append(wk * cyc[k % 4])
        res = torch.stack(out, dim=-1)
        if memo_on:
            self._memo = (tv, int(order), res)
        return res

    def __call__(self, t: Tensor) -> Tensor:
        return self.derivatives(t, 2)[..., 0]

    def value(self, t):  # pragma: no cover - __call__ is overridden
        raise NotImplementedError

    def describe(self) -> dict:
        return {"type": "analytic_sines", "amplitude": self.amplitude.reshape(-1).tolist(),
                "omega": self.omega_.reshape(-1).tolist(), "phase": self.phase_.reshape(-1).tolist(),
                "offset": self.offset_.reshape(-1).tolist()}
