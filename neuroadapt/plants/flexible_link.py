"""Single flexible-link manipulator, one assumed mode, tip-angle output (non-minimum phase).

Wang & Vidyasagar (1991) beam as used by Hoseini & Farrokhi
(hoseini_farrokhi_nn_output_feedback.md §3).  Physical state ``x = [θ, θ̇, q₁, q̇₁]`` (hub
angle, rad; its rate, rad/s; first modal coordinate and its rate), input the hub torque ``τ``
(N·m), output the tip angle ``y = θ + φ₁(h) q₁ / h`` (§3.3).

Equations of motion (§3.3, unit modal mass)::

    [I + q₁²  κ] [θ̈ ]   [τ − 2 q₁ q̇₁ θ̇     ]
    [κ        1] [q̈₁] = [−ω₁² q₁ + q₁ θ̇²  ]        D(q₁) = I + q₁² − κ²,   I = I_b + I_h

Two normalisations of the clamped-free mode shape ``φ₁`` (sheet §3.2, gap G2):

* ``"a"`` — mass-normalised, ``ρ_L ∫ φ₁² = 1``: ``φ₁(h) = 1.290994``, ``κ = 1.057465``;
  the physically consistent model (``I − κ² > 0``).
* ``"c"`` — the un-normalised eigenfunction ``W`` (tip value 2): ``φ₁(h) = 2``, ``κ = 1.638218``;
  the one the paper's printed gains were designed on.  Its modal mass matrix is indefinite
  (``I − κ² = −0.734``), so this "plant" is open-loop exponentially unstable and singular at
  ``|q₁| = √(κ² − I)`` (0.857 for the listed values).

Normal form (§3.4)::

    z₁ = θ + c_φ q₁,  z₂ = θ̇ + c_φ q̇₁,  η₁ = θ + q₁/κ,  η₂ = θ̇ + q̇₁/κ,   c_φ = φ₁(h)/h

and its linear design model ``(A, b, c)`` (§3.5, eq. 7 at actuator level)::

    ż₂ = −p (z₁ − η₁) + g τ,   η̇₂ = q (η₁ − z₁),
    q = ω₁² h / (κ φ₁(h) − h),  p = q + ω₁² I / (I − κ²),  g = (h − κ φ₁(h)) / (h (I − κ²)).
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import Dict, Tuple

import numpy as np
import torch

from .._validate import as_tensor
from ..errors import ConfigError
from ..registry import register
from .base import Plant

Tensor = torch.Tensor

#: First root of cos(βh) cosh(βh) = −1 (clamped-free beam), β₁h.
BETA1_H = 1.8751040687119611


def _sigma1() -> float:
    b = BETA1_H
    return (math.cosh(b) + math.cos(b)) / (math.sinh(b) + math.sin(b))


def eigenfunction(x, h: float):
    """Clamped-free eigenfunction ``W(x) = cosh βx − cos βx − σ₁ (sinh βx − sin βx)`` (§3.2), ``W(h) = 2``."""
    b = BETA1_H / h
    s1 = _sigma1()
    x = np.asarray(x, dtype=float)
    return np.cosh(b * x) - np.cos(b * x) - s1 * (np.sinh(b * x) - np.sin(b * x))


@lru_cache(maxsize=None)
def mode_constants(normalisation: str = "c", h: float = 1.2, rho_L: float = 2.0) -> Tuple[float, float]:
    """``(φ₁(h), κ)`` for the normalisation ``"a"`` (mass-normalised) or ``"c"`` (un-normalised ``W``).

    ``κ = ρ_L ∫₀ʰ x φ₁(x) dx`` (sheet §3.2), computed by Gauss–Legendre quadrature.
    """
    if normalisation not in ("a", "c"):
        raise ConfigError("plant.normalisation", f"must be 'a' (mass-normalised) or 'c' (un-normalised W), "
                                                 f"got {normalisation!r}")
    xg, wg = np.polynomial.legendre.leggauss(64)
    x = 0.5 * h * (xg + 1.0)
    w = 0.5 * h * wg
    W = eigenfunction(x, h)
    scale = 1.0 if normalisation == "c" else 1.0 / math.sqrt(rho_L * float(np.sum(w * W * W)))
    phi_h = float(eigenfunction(h, h)) * scale
    kappa = rho_L * float(np.sum(w * x * W)) * scale
    return phi_h, kappa


def design_model(I_b: float = 1.15, I_h: float = 0.8, omega1: float = 3.0, normalisation: str = "c",
                 h: float = 1.2, rho_L: float = 2.0) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear design model ``(A, b, c)`` in normal-form coordinates (sheet §3.5), torque input.

    Returns ``A`` (4, 4), ``b`` (4,), ``c`` (4,).
    """
    phi_h, kappa = mode_constants(normalisation, h, rho_L)
    I = I_b + I_h
    q = omega1 ** 2 * h / (kappa * phi_h - h)
    p = q + omega1 ** 2 * I / (I - kappa ** 2)
    g = (h - kappa * phi_h) / (h * (I - kappa ** 2))
    A = np.array([[0, 1, 0, 0], [-p, 0, p, 0], [0, 0, 0, 1], [-q, 0, q, 0]], dtype=float)
    b = np.array([0.0, g, 0.0, 0.0])
    c = np.array([1.0, 0.0, 0.0, 0.0])
    return A, b, c


@register("plant", "flexible_link")
class FlexibleLink(Plant):
    """Single flexible link with one clamped-free mode, tip output (hoseini_farrokhi §3).

    Parameters
    ----------
    I_b, I_h : float or (B,)
        Beam and hub inertias (kg m²); per member allowed (uncertainty sweeps).
    omega1 : float or (B,)
        First clamped-free modal frequency (rad/s).
    h : float
        Beam length (m).
    rho_L : float
        Linear density (kg/m).
    normalisation : {"a", "c"}
        Mode-shape normalisation (module docstring).
    D_min : float
        A member whose inertia determinant ``|D(q₁)|`` falls below this gets a non-finite
        derivative, which the loop's divergence guard records (sheet §3.8 hazard 1).
    x0 : (4,) or (B, 4)
        Initial physical state ``[θ, θ̇, q₁, q̇₁]``; default ``θ(0) = 1`` rad (§3.7).
    """

    n_states = 4
    n_inputs = 1
    n_outputs = 1

    def __init__(self, I_b=1.15, I_h=0.8, omega1=3.0, h: float = 1.2, rho_L: float = 2.0,
                 normalisation: str = "c", D_min: float = 1e-4, x0=None):
        super().__init__([1.0, 0.0, 0.0, 0.0] if x0 is None else x0)
        self.h_len = float(h)
        self.rho_L = float(rho_L)
        self.normalisation = normalisation
        self.phi_h, self.kappa = mode_constants(normalisation, self.h_len, self.rho_L)
        self.c_phi = self.phi_h / self.h_len
        for name, v in (("I_b", I_b), ("I_h", I_h), ("omega1", omega1)):
            t = as_tensor(v, f"plant.{name}").reshape(-1)
            if (t <= 0).any():
                raise ConfigError(f"plant.{name}", f"must be > 0, got {t.tolist()}")
            self.register_buffer(name, t)
        self.D_min = float(D_min)

    # ------------------------------------------------------------------ model
    @property
    def I(self) -> Tensor:
        """``I = I_b + I_h`` per member, ``(1|B,)``."""
        return self.I_b + self.I_h

    def D(self, x: Tensor) -> Tensor:
        """Inertia determinant ``D(q₁) = I + q₁² − κ²``, ``(B,)``."""
        return self.I.to(x.dtype) + x[:, 2] ** 2 - self.kappa ** 2

    def f(self, t, x, u):
        th_d, q, q_d = x[:, 1], x[:, 2], x[:, 3]
        tau = u[:, 0]
        I = self.I.to(x.dtype)
        w2 = self.omega1.to(x.dtype) ** 2
        f1 = tau - 2.0 * q * q_d * th_d
        f2 = -w2 * q + q * th_d ** 2
        D = I + q ** 2 - self.kappa ** 2
        bad = D.abs() < self.D_min
        D = torch.where(bad, torch.full_like(D, float("nan")), D)
        th_dd = (f1 - self.kappa * f2) / D
        q_dd = ((I + q ** 2) * f2 - self.kappa * f1) / D
        return torch.stack([th_d, th_dd, q_d, q_dd], dim=1)

    def h(self, t, x):
        return (x[:, 0] + self.c_phi * x[:, 2]).unsqueeze(1)

    # ------------------------------------------------------------------ normal form (§3.4)
    def to_normal(self, x: Tensor) -> Tensor:
        """``ξ = [z₁, z₂, η₁, η₂]`` from ``x = [θ, θ̇, q₁, q̇₁]`` (both ``(B, 4)``); a linear map ``ξ = T x``."""
        return x @ self.normal_form_matrix().to(x.dtype).T

    def from_normal(self, xi: Tensor) -> Tensor:
        """Inverse of :meth:`to_normal` (sheet §3.4 inverse map)."""
        k = self.kappa * self.phi_h - self.h_len
        z1, z2, e1, e2 = xi.unbind(1)
        q = self.kappa * self.h_len * (z1 - e1) / k
        q_d = self.kappa * self.h_len * (z2 - e2) / k
        return torch.stack([e1 - q / self.kappa, e2 - q_d / self.kappa, q, q_d], dim=1)

    def normal_form_matrix(self) -> Tensor:
        """``T`` (4, 4) with ``ξ = T x``."""
        c, ik = self.c_phi, 1.0 / self.kappa
        return torch.tensor([[1, 0, c, 0], [0, 1, 0, c], [1, 0, ik, 0], [0, 1, 0, ik]], dtype=torch.float64)

    def design_model(self, member: int = 0) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, b, c)`` of :func:`design_model` at this plant's parameters (member ``member``)."""
        pick = lambda v: float(v[member if v.numel() > 1 else 0])  # noqa: E731
        return design_model(pick(self.I_b), pick(self.I_h), pick(self.omega1), self.normalisation,
                             self.h_len, self.rho_L)

    def nominal_linear_model(self):
        """Jacobian linearisation in the physical coordinates (member 0)."""
        A, b, _ = self.design_model(0)
        T = self.normal_form_matrix().numpy()
        Ti = np.linalg.inv(T)
        return (torch.as_tensor(Ti @ A @ T), torch.as_tensor((Ti @ b).reshape(4, 1)))

    def control_gain(self, x: Tensor) -> Tensor:
        """True control gain ``ψ_u = ∂ż₂/∂τ = (h − κ φ₁(h)) / (h D(q₁))`` (§3.7), ``(B,)``."""
        return (self.h_len - self.kappa * self.phi_h) / (self.h_len * self.D(x))

    def zero_dynamics_rate(self, member: int = 0) -> float:
        """Unstable zero-dynamics rate ``√(ω₁² h / (κ φ₁(h) − h))`` (§3.4): the NMP zero at ``+`` this."""
        w = float(self.omega1[member if self.omega1.numel() > 1 else 0])
        return math.sqrt(w ** 2 * self.h_len / (self.kappa * self.phi_h - self.h_len))

    def describe(self) -> Dict[str, object]:
        d = super().describe()
        d.update(normalisation=self.normalisation, phi_h=self.phi_h, kappa=self.kappa, h=self.h_len, rho_L=self.rho_L)
        return d
