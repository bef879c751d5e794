"""Estimate maps ``θ̂_π = Π(θ̂)``: the identity and Yao's smooth box projection.

Shapes: ``theta`` is ``(B, p)`` (or any ``(..., p)``); the maps act component-wise and
return the same shape.
"""
from __future__ import annotations

import math
from typing import Optional

import torch

from .._validate import as_tensor
from ..errors import ConfigError

Tensor = torch.Tensor


class EstimateMap:
    """Base class of an estimate map ``Π: ℝᵖ → ℝᵖ`` read by a controller.

    Subclasses implement :meth:`__call__` with differentiable torch operations (so
    ``torch.func.grad``/``jacrev`` give ``Π′``, ``Π″``, … wherever a control law needs
    them) and may override :meth:`derivative` with the closed form.

    Attributes
    ----------
    order : int
        Smoothness class: Π is ``C^order``.  A backstepping design of relative degree ``n``
        needs ``order >= n − 1`` (Yao & Tomizuka 1997, after eq. 4).
    """

    order: int = 10 ** 9

    def __call__(self, theta: Tensor) -> Tensor:
        raise NotImplementedError

    def derivative(self, theta: Tensor) -> Tensor:
        """Diagonal of the Jacobian ``Π′(θ̂)`` (component-wise maps), same shape as ``theta``."""
        th = theta.detach()

        def f(v):
            return self(v).sum()

        return torch.func.grad(f)(th)

    def contains(self, theta_pi: Tensor, tol: float = 0.0) -> Tensor:
        """``(B,)`` bool: ``theta_pi`` lies in the image set ``Ω_θπ`` (every member if no bound)."""
        return torch.ones(theta_pi.shape[:-1], dtype=torch.bool, device=theta_pi.device)


class IdentityMap(EstimateMap):
    """``Π(θ̂) = θ̂`` (no projection; the adaptive controller AC of Yao & Tomizuka 1997)."""

    def __call__(self, theta):
        return theta

    def derivative(self, theta):
        return torch.ones_like(theta)


def _excursion(s: Tensor, eps: Tensor, ell: Tensor, m: int) -> Tensor:
    """``ε g(s)``, the excursion beyond a face for ``s >= 0`` (in ``[0, ε)``), forward value only."""
    if m == 1:
        return -eps * torch.expm1(-s / eps)
    a = torch.full_like(s, 1.0 / m)
    return eps * torch.special.gammainc(a, (s / ell).pow(m))


def _box_derivative(theta: Tensor, lo: Tensor, hi: Tensor, ell: Tensor, m: int) -> Tensor:
    """``π′(θ) = exp(−(s/ℓ)^m)``, ``s`` the distance to the box; differentiable (gives π″, π‴, …)."""
    s = torch.relu(theta - hi) + torch.relu(lo - theta)
    if m == 1:
        return torch.exp(-s / ell)
    return torch.exp(-(s / ell).pow(m))


class _SmoothBoxFn(torch.autograd.Function):
    """Π of :class:`SmoothBoxProjection` (order >= 2) as one autograd node.

    The forward value is the closed form; the backward multiplies by ``π′`` written with
    differentiable operations, so nested ``torch.func.grad`` gives every higher derivative
    (``π″ = −m s^{m−1}/ℓ^m π′`` beyond a face, 0 inside).  One node instead of a dozen
    keeps a backstepping law that differentiates Π at every step cheap, and avoids the
    singular derivative of ``igamma`` at 0 for ``m >= 2`` and torch's missing forward-mode
    derivative of ``igamma``.
    """

    generate_vmap_rule = True

    @staticmethod
    def forward(theta, lo, hi, eps, ell, m):
        s_hi = torch.clamp(theta - hi, min=0)
        s_lo = torch.clamp(lo - theta, min=0)
        return torch.clamp(theta, lo, hi) + _excursion(s_hi, eps, ell, m) - _excursion(s_lo, eps, ell, m)

    @staticmethod
    def setup_context(ctx, inputs, output):
        theta, lo, hi, eps, ell, m = inputs
        ctx.save_for_backward(theta, lo, hi, ell)
        ctx.save_for_forward(theta, lo, hi, ell)
        ctx.m = m

    @staticmethod
    def backward(ctx, grad):
        theta, lo, hi, ell = ctx.saved_tensors
        return grad * _box_derivative(theta, lo, hi, ell, ctx.m), None, None, None, None, None

    @staticmethod
    def jvp(ctx, g_theta, *_):
        theta, lo, hi, ell = ctx.saved_tensors
        return g_theta * _box_derivative(theta, lo, hi, ell, ctx.m)


class SmoothBoxProjection(EstimateMap):
    """Smooth projection of Yao & Tomizuka (1997), after Teel (1993): eqs. (3)–(7), (43).

    Component-wise, ``π_i`` is the identity on ``[θ_i,min, θ_i,max]``, nondecreasing, and
    maps ℝ into ``[θ_i,min − ε_i, θ_i,max + ε_i]`` (eq. 4).  Above the box, with
    ``s = θ̂_i − θ_i,max > 0``:

    * ``order = 1`` — the paper's eq. (43)::

          π_i = θ_i,max + ε_i (1 − exp(−s/ε_i)),      π_i′ = exp(−s/ε_i)

    * ``order = m >= 2`` — a ``C^m`` family that reduces to (43) at ``m = 1``
      (**ours, not the paper's**; yao_tomizuka_arc.md §8, G10), needed for relative degree
      ``n >= 3`` where the control law contains ``Π^{(n−1)}``::

          π_i′ = exp(−(s/ℓ)^m),   ℓ = ε_i / Γ(1 + 1/m),   π_i = θ_i,max + ε_i P(1/m, (s/ℓ)^m)

      (``P`` the regularised lower incomplete gamma function), mirrored below the box.

    In both cases ``0 < π_i′ <= 1`` (the derivative bound ``c_dπ`` of eq. 5 is 1 for
    ``Π′``), ``π_i′ = 1`` on the closed box, and the derivatives of order ``2..m`` are
    zero on the box and continuous across its faces.

    Parameters
    ----------
    theta_min, theta_max : array (p,)
        The box ``Ω_θ`` of eq. (2); ``theta_min < theta_max``.
    eps : float or array (p,)
        Margins ``ε_θi > 0`` of the image set ``Ω_θπ``.
    order : int
        Smoothness ``m >= 1`` (1: eq. 43).

    Notes
    -----
    The Lyapunov term of eq. (6), ``V_θ = Σ_i (1/γ_i) ∫_{θ_i}^{θ̂_i} (π_i(ν) − θ_i) dν``, has the
    gradient ``(Π(θ̂) − θ)ᵀ Γ⁻¹`` (eq. 7); :meth:`lyapunov` evaluates it (closed form for
    ``order = 1``, quadrature otherwise).
    """

    def __init__(self, theta_min, theta_max, eps=1.0, order: int = 1):
        lo = as_tensor(theta_min, "projection.theta_min")
        hi = as_tensor(theta_max, "projection.theta_max")
        if lo.ndim != 1 or hi.shape != lo.shape:
            raise ConfigError("projection.theta_max", f"theta_min and theta_max must be vectors of equal length, "
                                                      f"got {lo.tolist()} and {hi.tolist()}")
        if not (lo < hi).all():
            raise ConfigError("projection.theta_max", f"must exceed theta_min component-wise; theta_min="
                                                      f"{lo.tolist()}, theta_max={hi.tolist()}")
        e = as_tensor(eps, "projection.eps")
        if e.ndim == 0:
            e = e.expand(lo.shape).clone()
        if e.shape != lo.shape or not (e > 0).all():
            raise ConfigError("projection.eps", f"must be > 0, a scalar or {lo.shape[0]} values, got {e.tolist()}")
        if isinstance(order, bool) or int(order) != order or int(order) < 1:
            raise ConfigError("projection.order", f"must be an integer >= 1, got {order!r}")
        self.theta_min, self.theta_max, self.eps = lo, hi, e
        self.order = int(order)
        self.p = lo.shape[0]
        #: length scale ℓ of the order-m family (ℓ = ε for m = 1)
        self.ell = e / math.gamma(1.0 + 1.0 / self.order)

    @property
    def theta_M(self) -> Tensor:
        """``θ_M = θ_max − θ_min + ε_θ`` (p,): bounds ``|Π(θ̂) − θ|`` for ``θ ∈ Ω_θ`` (Yao §3)."""
        return self.theta_max - self.theta_min + self.eps

    @property
    def image_min(self) -> Tensor:
        return self.theta_min - self.eps

    @property
    def image_max(self) -> Tensor:
        return self.theta_max + self.eps

    def _tail(self, s: Tensor, eps: Tensor, ell: Tensor) -> Tensor:
        """``ε g(s)`` for ``s >= 0``: the excursion beyond a face, in ``[0, ε)``."""
        return _excursion(s, eps, ell, self.order)

    def __call__(self, theta: Tensor) -> Tensor:
        if theta.shape[-1] != self.p:
            raise ConfigError("projection", f"expects {self.p} parameters, got shape {tuple(theta.shape)}")
        lo, hi, eps = self.theta_min.to(theta), self.theta_max.to(theta), self.eps.to(theta)
        if self.order == 1:
            # eq. (43) with few differentiable operations: c = clamp(θ̂) has derivative 1 on the closed box
            # and 0 outside; v = θ̂ − c is the signed excursion beyond a face (0 on the box), and
            # π = c + sign(v) ε (1 − e^{−|v|/ε}); so π′ = 1 exactly on the faces and e^{−|v|/ε} beyond them
            c = torch.clamp(theta, lo, hi)
            v = theta - c
            return c - eps * torch.sign(v) * torch.expm1(-v.abs() / eps)
        return _SmoothBoxFn.apply(theta, lo, hi, eps, self.ell.to(theta), self.order)

    def derivative(self, theta: Tensor) -> Tensor:
        """``π_i′(θ̂_i)`` in closed form (eq. 43 for ``order = 1``)."""
        return _box_derivative(theta, self.theta_min.to(theta), self.theta_max.to(theta), self.ell.to(theta),
                               self.order)

    def contains(self, theta_pi: Tensor, tol: float = 0.0) -> Tensor:
        lo = self.image_min.to(theta_pi) - tol
        hi = self.image_max.to(theta_pi) + tol
        return ((theta_pi >= lo) & (theta_pi <= hi)).all(-1)

    def lyapunov(self, theta_hat: Tensor, theta: Tensor, Gamma_diag: Tensor) -> Tensor:
        """``V_θ(θ̂, θ)`` of eq. (6), ``(B,)``; ``Gamma_diag`` (p,) or (B, p) is ``diag Γ``.

        ``θ`` must lie in the box ``Ω_θ``.  The integral is split at the faces: inside the box
        ``∫(ν − θ)dν`` is exact; beyond a face it is ``∫(π(ν) − θ)dν``, closed form for
        ``order = 1`` and 64-point Gauss–Legendre quadrature otherwise.
        """
        th_hat = theta_hat
        th = theta.to(th_hat)
        lo = self.theta_min.to(th_hat)
        hi = self.theta_max.to(th_hat)
        # part inside the box: ∫_θ^{clamp(θ̂)} (ν − θ) dν
        c = torch.maximum(torch.minimum(th_hat, hi), lo)
        v = 0.5 * (c - th) ** 2
        s_hi = torch.clamp(th_hat - hi, min=0)
        s_lo = torch.clamp(lo - th_hat, min=0)
        v = v + self._excursion_integral(s_hi, hi - th) + self._excursion_integral(s_lo, th - lo)
        return (v / Gamma_diag.to(th_hat)).sum(-1)

    def _excursion_integral(self, s: Tensor, offset: Tensor) -> Tensor:
        """``∫_0^s (offset + ε g(σ)) dσ`` (the face-to-θ distance ``offset >= 0`` plus the tail)."""
        eps = self.eps.to(s)
        if self.order == 1:
            # ∫ ε(1 − e^{−σ/ε}) dσ = ε s − ε² (1 − e^{−s/ε})
            return offset * s + eps * s + eps * eps * torch.expm1(-s / eps)
        x, w = _gauss_legendre(64, s.dtype)
        sig = 0.5 * s.unsqueeze(-1) * (x + 1.0)
        vals = self._tail(sig, eps.unsqueeze(-1), self.ell.to(s).unsqueeze(-1))
        return offset * s + 0.5 * s * (vals * w).sum(-1)

    def __repr__(self) -> str:
        return (f"SmoothBoxProjection(theta_min={self.theta_min.tolist()}, theta_max={self.theta_max.tolist()}, "
                f"eps={self.eps.tolist()}, order={self.order})")


_GL_CACHE: dict = {}


def _gauss_legendre(n: int, dtype) -> tuple:
    key = (n, dtype)
    if key not in _GL_CACHE:
        import numpy as np

        x, w = np.polynomial.legendre.leggauss(n)
        _GL_CACHE[key] = (torch.as_tensor(x, dtype=dtype), torch.as_tensor(w, dtype=dtype))
    return _GL_CACHE[key]


def as_estimate_map(obj: Optional[object], field: str = "projection") -> EstimateMap:
    """``None`` → :class:`IdentityMap`; an :class:`EstimateMap` passes through; anything else is an error."""
    if obj is None:
        return IdentityMap()
    if isinstance(obj, EstimateMap):
        return obj
    raise ConfigError(field, f"expected an EstimateMap (e.g. SmoothBoxProjection) or None, got {type(obj).__name__}")
