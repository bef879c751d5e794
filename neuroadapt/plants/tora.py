"""TORA: translational oscillator with rotational actuator (hoseini_farrokhi_nn_output_feedback.md §4).

Physical state ``x = [x_c, ẋ_c, θ, θ̇]`` (cart displacement, m; its rate; rotor angle, rad; its
rate), input the rotor torque ``τ`` (N·m), output ``y = θ`` (§4.1)::

    (M + m) ẍ_c + m l (θ̈ cos θ − θ̇² sin θ) = −k x_c,      (J + m l²) θ̈ + m l ẍ_c cos θ = τ

Benchmark parameters (Bupp–Bernstein–Coppola RTAC, §4.2): ``M = 1.3608`` kg, ``m = 0.096`` kg,
``J = 0.0002175`` kg m², ``l = 0.0592`` m, ``k = 186.3`` N/m.

Normal form (§4.3)::

    z₁ = θ, z₂ = θ̇, η₁ = x_c + ε' sin θ, η₂ = ẋ_c + ε' cos θ θ̇,   ε' = m l / (M + m)

with the input-free internal dynamics ``η̇₁ = η₂``, ``η̇₂ = −k/(M+m) (η₁ − ε' sin z₁)``.
"""
from __future__ import annotations

import math
from typing import Tuple

import numpy as np
import torch

from .._validate import as_tensor
from ..errors import ConfigError
from ..registry import register
from .base import Plant

Tensor = torch.Tensor

#: Benchmark parameters (sheet §4.2).
TORA_PARAMS = dict(M=1.3608, m=0.096, J=0.0002175, l=0.0592, k=186.3)


def tora_design_model(M=1.3608, m=0.096, J=0.0002175, l=0.0592, k=186.3):
    """Linear design model ``(A, b, c)`` in normal-form coordinates ``[z₁, z₂, η₁, η₂]`` (sheet §4.3).

    ``a₂₃ = m l k / D₀``, ``a₂₁ = −a₂₃ ε'``, ``g = (M + m)/D₀``, ``a₄₃ = −k/(M + m)``, ``a₄₁ = −a₄₃ ε'``,
    ``D₀ = (J + m l²)(M + m) − m² l²``.
    """
    D0 = (J + m * l * l) * (M + m) - (m * l) ** 2
    ep = m * l / (M + m)
    a23 = m * l * k / D0
    a43 = -k / (M + m)
    A = np.array([[0, 1, 0, 0], [-a23 * ep, 0, a23, 0], [0, 0, 0, 1], [-a43 * ep, 0, a43, 0]], dtype=float)
    b = np.array([0.0, (M + m) / D0, 0.0, 0.0])
    c = np.array([1.0, 0.0, 0.0, 0.0])
    return A, b, c


@register("plant", "tora")
class TORA(Plant):
    """TORA with rotor-angle output (hoseini_farrokhi §4); parameters per member allowed.

    Parameters
    ----------
    M, m, J, l, k : float or (B,)
        Cart mass (kg), rotor mass (kg), rotor inertia (kg m²), rotor eccentricity (m), spring (N/m).
    x0 : (4,) or (B, 4)
        Initial ``[x_c, ẋ_c, θ, θ̇]``; default ``x_c(0) = 0.02`` m (§4.4, gap G6).
    """

    n_states = 4
    n_inputs = 1
    n_outputs = 1

    def __init__(self, M=1.3608, m=0.096, J=0.0002175, l=0.0592, k=186.3, x0=None):
        super().__init__([0.02, 0.0, 0.0, 0.0] if x0 is None else x0)
        for name, v in (("M", M), ("m", m), ("J", J), ("l", l), ("k", k)):
            t = as_tensor(v, f"plant.{name}").reshape(-1)
            if (t <= 0).any():
                raise ConfigError(f"plant.{name}", f"must be > 0, got {t.tolist()}")
            self.register_buffer(name if name != "m" else "m_r", t)

    @property
    def epsilon(self) -> Tensor:
        """Coupling ``ε = m l / √((J + m l²)(M + m))`` (0.2001 for the benchmark), ``(1|B,)``."""
        return self.m_r * self.l / torch.sqrt((self.J + self.m_r * self.l ** 2) * (self.M + self.m_r))

    def f(self, t, x, u):
        dt = x.dtype
        M, m, J, l, k = (v.to(dt) for v in (self.M, self.m_r, self.J, self.l, self.k))
        xc, xd, th, thd = x.unbind(1)
        tau = u[:, 0]
        c, s = torch.cos(th), torch.sin(th)
        a11, a12, a22 = M + m, m * l * c, J + m * l * l
        r1 = -k * xc + m * l * thd ** 2 * s
        r2 = tau
        det = a11 * a22 - a12 * a12
        xdd = (a22 * r1 - a12 * r2) / det
        thdd = (a11 * r2 - a12 * r1) / det
        return torch.stack([xd, xdd, thd, thdd], dim=1)

    def h(self, t, x):
        return x[:, 2:3]

    def _eps_prime(self, dtype):
        return (self.m_r * self.l / (self.M + self.m_r)).to(dtype)

    def to_normal(self, x: Tensor) -> Tensor:
        """``ξ = [θ, θ̇, x_c + ε' sin θ, ẋ_c + ε' cos θ θ̇]`` (§4.3), ``(B, 4)``."""
        ep = self._eps_prime(x.dtype)
        xc, xd, th, thd = x.unbind(1)
        return torch.stack([th, thd, xc + ep * torch.sin(th), xd + ep * torch.cos(th) * thd], dim=1)

    def from_normal(self, xi: Tensor) -> Tensor:
        """Inverse of :meth:`to_normal`."""
        ep = self._eps_prime(xi.dtype)
        z1, z2, e1, e2 = xi.unbind(1)
        return torch.stack([e1 - ep * torch.sin(z1), e2 - ep * torch.cos(z1) * z2, z1, z2], dim=1)

    def design_model(self, member: int = 0) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, b, c)`` of :func:`tora_design_model` at this plant's parameters."""
        pick = lambda v: float(v[member if v.numel() > 1 else 0])  # noqa: E731
        return tora_design_model(pick(self.M), pick(self.m_r), pick(self.J), pick(self.l), pick(self.k))

    def nominal_linear_model(self):
        return self.linearize()

    def describe(self):
        return {"M": self.M.tolist(), "m": self.m_r.tolist(), "J": self.J.tolist(), "l": self.l.tolist(),
                "k": self.k.tolist(), "x0": self.x0.tolist()}
