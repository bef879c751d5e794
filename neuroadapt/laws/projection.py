"""Projections wrapping a law's rate so the weights stay in a bounded set.

Both act per output column ``θ_j = Θ[:, :, j]`` (``m`` entries) and, after each step,
:meth:`post_step` maps a column that left the set by integration error back onto it,
so ``Θ`` stays in the set exactly.
"""
from __future__ import annotations

import torch

from .._validate import as_tensor, positive
from ..errors import ConfigError
from ..registry import register
from .base import Projection


@register("projection", "norm_ball")
class NormBallProjection(Projection):
    """Smooth projection onto ``‖θ_j‖ ≤ radius`` (Lavretsky & Wise, *Robust and Adaptive Control*, §11.4).

    Convex function ``f(θ) = ((1+ε)‖θ‖² − R²) / (ε R²)``: ``f ≤ 0`` inside ``R/√(1+ε)``,
    ``f = 1`` on the ball's surface.  With ``ẏ = Γy`` the law's unprojected rate::

        Proj_Γ(θ, ẏ) = ẏ − Γ∇f ∇fᵀ ẏ f / (∇fᵀ Γ ∇f)   if f > 0 and ∇fᵀẏ > 0,  else ẏ,

    so ``df/dt = ∇fᵀẏ (1 − f) ≤ 0`` on the surface and the ball is invariant.

    Parameters
    ----------
    radius : float
        Ball radius R > 0.
    eps : float
        Width ε > 0 of the transition layer (default 0.1).
    """

    def __init__(self, radius: float, eps: float = 0.1):
        self.radius = positive(radius, "law.projection.radius")
        self.eps = positive(eps, "law.projection.eps")

    def __call__(self, Theta, rate, gamma_apply):
        R2 = self.radius ** 2
        sq = (Theta * Theta).sum(1, keepdim=True)  # (B, 1, p)
        f = ((1 + self.eps) * sq - R2) / (self.eps * R2)
        g = (2 * (1 + self.eps) / (self.eps * R2)) * Theta  # ∇f  (B, m, p)
        gy = (g * rate).sum(1, keepdim=True)
        Gg = gamma_apply(g)
        den = (g * Gg).sum(1, keepdim=True)
        active = (f > 0) & (gy > 0)
        corr = Gg * (gy * f / torch.where(den > 0, den, torch.ones_like(den)))
        return torch.where(active, rate - corr, rate)

    def post_step(self, Theta):
        n = torch.linalg.vector_norm(Theta, dim=1, keepdim=True)
        return torch.where(n > self.radius, Theta * (self.radius / n), Theta)

    def contains(self, Theta, tol=0.0):
        return (torch.linalg.vector_norm(Theta, dim=1) <= self.radius * (1 + tol)).all(-1)


@register("projection", "box")
class BoxProjection(Projection):
    """Projection onto the box ``low ≤ Θ ≤ high`` (element-wise; needs a scalar or diagonal Γ).

    A component at a face with its rate pointing out of the box has its rate set to zero.

    Parameters
    ----------
    low, high : float or array broadcastable to (m, p)
    """

    requires_diagonal_gamma = True

    def __init__(self, low, high):
        self.low = as_tensor(low, "law.projection.low")
        self.high = as_tensor(high, "law.projection.high")
        if (self.low >= self.high).any():
            raise ConfigError("law.projection.high", f"must exceed low everywhere; low={self.low.tolist()}, "
                                                     f"high={self.high.tolist()}")

    def bind(self, m, p):
        try:
            torch.broadcast_shapes(self.low.shape, (m, p))
            torch.broadcast_shapes(self.high.shape, (m, p))
        except RuntimeError:
            raise ConfigError("law.projection", f"low/high shapes {tuple(self.low.shape)}/{tuple(self.high.shape)} "
                                                f"do not broadcast to the weight shape ({m}, {p})") from None

    def __call__(self, Theta, rate, gamma_apply):
        lo, hi = self.low.to(Theta.dtype), self.high.to(Theta.dtype)
        out = ((Theta >= hi) & (rate > 0)) | ((Theta <= lo) & (rate < 0))
        return torch.where(out, torch.zeros_like(rate), rate)

    def post_step(self, Theta):
        return torch.maximum(torch.minimum(Theta, self.high.to(Theta.dtype)), self.low.to(Theta.dtype))

    def contains(self, Theta, tol=0.0):
        return ((Theta >= self.low - tol) & (Theta <= self.high + tol)).flatten(1).all(1)


