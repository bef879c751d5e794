"""A backstepping state-feedback law for the TORA — a **stand-in** for Karagiannis et al. (2005).

Hoseini & Farrokhi compare with the global output-feedback backstepping / small-gain design
of Karagiannis, Jiang, Ortega & Astolfi (2005, *Automatica*), whose law, observer and gains
could not be recovered (hoseini_farrokhi_nn_output_feedback.md §4.5, gap G6).  This module
gives a clearly labelled substitute in the spirit of the cascade designs for the TORA
(Janković, Fontaine & Kokotović 1996): **it is not the Karagiannis et al. law, and it uses the
full state and the exact model**.

Design, in the normal form of :class:`~neuroadapt.plants.tora.TORA` (sheet §4.3)::

    η̇₁ = η₂,   η̇₂ = −ω² (η₁ − ε' sin z₁),   ż₁ = z₂,   ż₂ = a(ξ) + g(ξ) τ,   ω² = k/(M + m)

* virtual control for the oscillator: ``z₁* = −arctan(c η₂)``, so that ``η̇₂ = −ω² η₁ −
  ω² ε' sin(arctan(c η₂))`` is a damped oscillator (the damping term has the sign of ``η₂``);
* backstepping on ``e₁ = z₁ − z₁*``, ``e₂ = z₂ − ż₁*``: ``τ = (z̈₁* − k₁ e₁ − k₂ e₂ − a(ξ)) / g(ξ)``,
  which makes ``ë₁ + k₂ ė₁ + k₁ e₁ = 0``.  ``ż₁*`` and ``z̈₁*`` are exact time derivatives along the
  input-free η-dynamics, in closed form (:meth:`TORABacksteppingStandIn.virtual_derivatives`).
"""
from __future__ import annotations

import torch

from neuroadapt.controllers.base import Controller
from neuroadapt.errors import BuildError, ConfigError
from neuroadapt.plants.tora import TORA
from neuroadapt.registry import register

Tensor = torch.Tensor


@register("controller", "tora_backstepping_standin")
class TORABacksteppingStandIn(Controller):
    """Stand-in comparison law for the TORA (not Karagiannis et al. 2005; see the module docstring).

    Parameters
    ----------
    c : float
        Slope of the virtual control ``z₁* = −arctan(c η₂)`` (s/m).
    k1, k2 : float
        Gains of the ``e₁`` error dynamics ``ë₁ + k₂ ė₁ + k₁ e₁ = 0`` (1/s², 1/s).

    Reads the plant state ``x`` (state feedback).  Writes ``u``, ``z1_star``.
    """

    def __init__(self, c: float = 2.5, k1: float = 400.0, k2: float = 40.0):
        super().__init__()
        for f, v in (("c", c), ("k1", k1), ("k2", k2)):
            if not float(v) > 0:
                raise ConfigError(f"controller.{f}", f"must be > 0, got {v!r}")
        self.c, self.k1, self.k2 = float(c), float(k1), float(k2)

    def bind(self, loop):
        if not isinstance(loop.plant, TORA):
            raise BuildError(f"controller (TORABacksteppingStandIn) is designed for the TORA plant, got "
                             f"{type(loop.plant).__name__}")
        self.plant = loop.plant

    def z1_star(self, xi: Tensor) -> Tensor:
        """``z₁* = −arctan(c η₂)``, ``(B,)``."""
        return -torch.atan(self.c * xi[:, 3])

    def virtual_derivatives(self, xi: Tensor):
        """``(z₁*, ż₁*, z̈₁*)`` along the input-free η-dynamics, in closed form, each ``(B,)``.

        With ``s(η₂) = −arctan(c η₂)`` and ``F = η̇₂ = −ω²(η₁ − ε' sin z₁)``:
        ``ż₁* = s' F``, ``z̈₁* = s'' F² + s' Ḟ``, ``Ḟ = −ω²(η₂ − ε' cos z₁ z₂)``.
        """
        p = self.plant
        dt = xi.dtype
        ep = (p.m_r * p.l / (p.M + p.m_r)).to(dt)
        w2 = (p.k / (p.M + p.m_r)).to(dt)
        z1, z2, e1, e2 = xi.unbind(1)
        c = self.c
        den = 1.0 + (c * e2) ** 2
        s1 = -c / den
        s2 = 2.0 * c ** 3 * e2 / den ** 2
        F = -w2 * (e1 - ep * torch.sin(z1))
        Fd = -w2 * (e2 - ep * torch.cos(z1) * z2)
        return -torch.atan(c * e2), s1 * F, s2 * F * F + s1 * Fd

    def output(self, t, s, sig):
        x = sig["x"]
        p = self.plant
        xi = p.to_normal(x)
        z1s, dz1s, ddz1s = self.virtual_derivatives(xi)
        zero = torch.zeros_like(x[:, :1])
        # ż₂ = θ̈ = a + g τ from the plant model (θ̈ is affine in τ)
        a = p.f(t, x, zero)[:, 3]
        g = p.f(t, x, zero + 1.0)[:, 3] - a
        e1 = xi[:, 0] - z1s
        e2 = xi[:, 1] - dz1s
        v = ddz1s - self.k1 * e1 - self.k2 * e2
        tau = (v - a) / g
        return {"u": tau.unsqueeze(1), "z1_star": z1s.unsqueeze(1)}
