"""Adaptive observer for a nonlinearly parametrized plant ``y = W(s, p) u`` (Annaswamy et al. 2001, §9.4.3).

``papers/annaswamy_nlp_minmax.md`` §3, eqs. (9.56)–(9.64), for ``n = 2``.  The plant
``W(s, p) = (b1(p) s + b2(p)) / (s² + a1(p) s + a2(p))`` is written in the non-minimal form
(9.57)–(9.61) with ``Λ = −λ0`` (scalar) and ``ℓ = 1``::

    dy/dt = −λ y + f(p)ᵀ ξ,   ξ = [u, ω1, y, ω2],   dω1/dt = −λ0 ω1 + u,   dω2/dt = −λ0 ω2 + y
    f(p) = [c0, c, d0, d] = [b1,  b2 − λ0 b1,  λ + λ0 − a1,  λ λ0 − λ0 d0 − a2]

(the map by matching ``W`` to the filters, zero initial states).  Observer (9.62) and law (9.64)::

    dŷ/dt = −λ ŷ + f(p̂)ᵀξ − a0 sat(e1/ε),    e1 = ŷ − y,    e_ε = e1 − ε sat(e1/ε)
    dp̄/dt = −γ_p e_ε ω0 − γ (p̄ − p̂),          p̂ = Π_P(p̄)
    a0 = min_ω max_{p∈P} sign(e_ε)[(f̂ − f(p))ᵀξ − ω(p̂ − p)]

solved as the θ-type problem for ``f_o(p) = −f(p)ᵀξ`` (ω0 = −ω′) with the concave cover
(Lemma 3.4) on a p grid, since the curvature of ``f(p)ᵀξ`` changes with ``ξ(t)``.  The sign
inside the band is taken as ``sign(e1)``.  ``law="gradient"`` replaces the tuning functions
by ``a0 = 0``, ``ω0 = ∂(f(p̂)ᵀξ)/∂p̂`` — the gradient law the chapter says can fail.
"""
from __future__ import annotations

from typing import Callable, Optional

import torch

from .._validate import nonneg, positive
from ..errors import BuildError, ConfigError
from ..laws.minmax import concave_cover, dead_zone_error, lemma31, sat
from ..registry import register
from ..sim.block import StateDecl
from .base import Observer

Tensor = torch.Tensor

__all__ = ["NLPAdaptiveObserver"]


@register("observer", "nlp_adaptive")
class NLPAdaptiveObserver(Observer):
    """Min–max adaptive observer (9.62)–(9.64) for a second-order ``W(s, p)``.

    Parameters
    ----------
    coeffs : callable
        ``coeffs(p) -> (a1, a2, b1, b2)``, torch, elementwise in ``p`` (any shape).
    p_bounds : (float, float)
        ``P = [p_min, p_max]`` (A2-1).
    p0 : float
        Initial estimate in P.
    lam, lam0 : float
        ``λ > 0`` of (9.57) and the filter pole ``λ0 > 0`` (``Λ = −λ0``).
    gamma_p, gamma : float
        Adaptation gain and projection pull-back of (9.64).
    eps : float
        Dead-zone width ε.
    law : {"minmax", "gradient"} or list of them (one per batch member)
    n_grid : int
        p grid of the concave cover.
    curvature : callable, optional
        ``curvature(xi) -> (B,)`` ±1, the curvature in p of ``f_o(p) = −f(p)ᵀξ`` when it is known
        (declared): Lemma 3.1 is used instead of the concave cover.

    States: ``yhat``, ``w1``, ``w2``, ``p_bar`` (each ``(1,)``).
    Signals: ``yhat``, ``e1``, ``e_eps``, ``p_hat``.
    """

    def __init__(self, coeffs: Callable, p_bounds, p0: float, lam: float = 1.0, lam0: float = 1.0,
                 gamma_p: float = 1.0, gamma: float = 1.0, eps: float = 1e-3, law="minmax",
                 n_grid: int = 201, curvature: Optional[Callable] = None, input_signal: str = "u_cmd",
                 output_signal: str = "y"):
        super().__init__(input_signal, output_signal)
        if not callable(coeffs):
            raise ConfigError("observer.coeffs", f"must be callable p -> (a1, a2, b1, b2), got {coeffs!r}")
        self.coeffs = coeffs
        lo, hi = (float(v) for v in p_bounds)
        if not lo < hi or not lo <= float(p0) <= hi:
            raise ConfigError("observer.p_bounds", f"need p_min < p_max with p0 inside, got {p_bounds!r}, p0={p0!r}")
        self.p_min, self.p_max, self.p0 = lo, hi, float(p0)
        self.lam = positive(lam, "observer.lam")
        self.lam0 = positive(lam0, "observer.lam0")
        self.gamma_p = nonneg(gamma_p, "observer.gamma_p")
        self.gamma = nonneg(gamma, "observer.gamma")
        self.eps = positive(eps, "observer.eps")
        laws = [law] if isinstance(law, str) else list(law)
        if not laws or any(l not in ("minmax", "gradient") for l in laws):
            raise ConfigError("observer.law", f"must be 'minmax', 'gradient' or a per-member list of them, got {law!r}")
        self.law = law
        self.register_buffer("_grad_mask", torch.tensor([l == "gradient" for l in laws]))
        # decided here, not from the mask in the step: a branch on a tensor's value cannot be traced
        self._all_gradient = all(l == "gradient" for l in laws)
        if curvature is not None and not callable(curvature):
            raise ConfigError("observer.curvature", f"must be callable xi -> (B,) of ±1, got {curvature!r}")
        self.curvature = curvature
        self.register_buffer("grid", torch.linspace(lo, hi, int(n_grid), dtype=torch.float64))

    def f_of_p(self, p: Tensor) -> Tensor:
        """``f(p) = [c0, c, d0, d]``, shape ``(*p.shape, 4)`` (non-minimal map, module docstring)."""
        a1, a2, b1, b2 = self.coeffs(p)
        a1, a2, b1, b2 = (torch.as_tensor(v, dtype=p.dtype) * torch.ones_like(p) for v in (a1, a2, b1, b2))
        d0 = self.lam + self.lam0 - a1
        return torch.stack([b1, b2 - self.lam0 * b1, d0, self.lam * self.lam0 - self.lam0 * d0 - a2], -1)

    def bind(self, loop):
        if getattr(loop.plant, "n_outputs", None) not in (1, None):
            raise BuildError(f"observer (NLP adaptive) needs a single-output plant, got {loop.plant.n_outputs}")

    def state_decl(self):
        return {"yhat": StateDecl((1,)), "w1": StateDecl((1,)), "w2": StateDecl((1,)), "p_bar": StateDecl((1,))}

    def initial_state(self, batch, dtype, device):
        z = torch.zeros(1, dtype=dtype)
        return {"yhat": z, "w1": z, "w2": z, "p_bar": torch.tensor([self.p0], dtype=dtype)}

    def p_hat(self, p_bar: Tensor) -> Tensor:
        return p_bar.clamp(self.p_min, self.p_max)

    def output(self, t, s, sig):
        y = self._y(sig)
        e1 = s["yhat"] - y
        return {"yhat": s["yhat"], "e1": e1, "e_eps": dead_zone_error(e1, self.eps), "p_hat": self.p_hat(s["p_bar"])}

    def tuning(self, xi: Tensor, p_hat: Tensor, sigma: Tensor):
        """``(a0, ω0)`` of (9.64) for ``ξ`` ``(B, 4)``, ``p̂`` ``(B,)``, ``σ`` ``(B,)``."""
        with torch.enable_grad():
            ph = p_hat.detach().clone().requires_grad_(True)
            fxi_hat = (self.f_of_p(ph) * xi).sum(-1)
            (dfxi,) = torch.autograd.grad(fxi_hat.sum(), ph)
        fxi_hat, dfxi = fxi_hat.detach(), dfxi.detach()
        grad_only = self._grad_mask.expand(xi.shape[0]) if self._grad_mask.numel() == 1 else self._grad_mask
        if self._all_gradient:
            return torch.zeros_like(p_hat), dfxi
        if self.curvature is not None:
            # Lemma 3.1 for f_o(p) = −f(p)ᵀξ with its curvature declared: σ f_o convex <=> σ·c > 0
            ends = torch.tensor([self.p_min, self.p_max], dtype=xi.dtype)
            fe = -(self.f_of_p(ends).unsqueeze(0) * xi.unsqueeze(1)).sum(-1)
            c = self.curvature(xi)
            a0, w_prime = lemma31(fe[:, 0], fe[:, 1], -fxi_hat, -dfxi, p_hat, self.p_min, self.p_max, sigma,
                                  sigma * c > 0)
        else:
            fg = -(self.f_of_p(self.grid).unsqueeze(0) * xi.unsqueeze(1)).sum(-1)      # f_o on the grid (B, N)
            a0, w_prime = concave_cover(self.grid, fg, p_hat, -fxi_hat, -dfxi, sigma, margin=True)
        a0 = torch.where(grad_only, torch.zeros_like(a0), a0)
        w0 = torch.where(grad_only, dfxi, -w_prime)
        return a0, w0

    def derivative(self, t, s, sig):
        B = s["w1"].shape[0]
        u = self._u(sig)[:, :1].expand(B, 1)
        y = self._y(sig)[:, :1].expand(B, 1)
        xi = torch.cat([u, s["w1"], y, s["w2"]], 1)
        p_hat = self.p_hat(s["p_bar"])[:, 0]
        e1 = (s["yhat"] - y)[:, 0]
        e_eps = dead_zone_error(e1, self.eps)
        a0, w0 = self.tuning(xi, p_hat, torch.sign(e1))
        fhat = (self.f_of_p(p_hat) * xi).sum(-1)
        dyhat = -self.lam * s["yhat"][:, 0] + fhat - a0 * sat(e1 / self.eps)
        dp = -self.gamma_p * e_eps * w0 - self.gamma * (s["p_bar"][:, 0] - p_hat)
        return {"yhat": dyhat.unsqueeze(1), "w1": -self.lam0 * s["w1"] + u, "w2": -self.lam0 * s["w2"] + y,
                "p_bar": dp.unsqueeze(1)}
