r"""Tao (2001), §10.8: three-step adaptive backstepping with the modification ``f_s`` (10.131–10.142).

A configuration of :class:`~neuroadapt.controllers.backstepping.BacksteppingARC` (no second
backstepping): mode ``"AC"`` (no robust terms, ``θ̂_s`` read directly), no trajectory
filter and no trajectory initialisation (the reference ``r, ṙ, r̈, r⃛`` is tracked directly;
the sheet's ``V(0)`` needs ``z_2(0) ≠ 0``), ``w = 1``, and the plug-in
``modification = f_s(θ_s) θ_s``.  With these settings the recursion of ``BacksteppingARC``
is term by term Tao's (tao_deadzone_inverse.md §2.5), since Tao's tuning functions carry
``Γ_s`` (``τ_j^Tao = Γ_s τ_j``)::

    z_1 = x_1 − r,   α_1 = −c_1 z_1 − θ_sᵀφ_1 + ṙ                                     (10.134)
    z_2 = x_2 − α_1, α_2 = −z_1 − c_2 z_2 + ∂α_1/∂x_1 x_2 + ∂α_1/∂θ_s Γ_s(τ_2 − f_s θ_s)
                           + ∂α_1/∂r ṙ + ∂α_1/∂ṙ r̈ − θ_sᵀw_2                           (10.138)
    z_3 = x_3 − α_2,
    u_d = [−z_2 − c_3 z_3 − φ_0 + Σ_k ∂α_2/∂x_k x_{k+1} + ∂α_2/∂θ_s θ̇_s
           + Σ_k ∂α_2/∂r^{(k−1)} r^{(k)} − (θ_sᵀ − z_2 ∂α_1/∂θ_s Γ_s) w_3] / β_0          (10.141)
    θ̇_s = Γ_s Σ_l z_l w_l − Γ_s f_s(θ_s) θ_s                                           (10.142)

(``BacksteppingARC``'s ``p_2 Γ ω_3`` is the ``z_2 ∂α_1/∂θ_s Γ_s w_3`` term.)  The partial
derivatives, ``∂f_s/∂θ_s`` inside ``∂α_2/∂θ_s`` included, come from ``torch.func.grad``
(§2.6).  Order of evaluation (§2.7): the reference's derivatives, then ``z_1, α_1, w_1, τ_1``,
``z_2, w_2, τ_2, α_2``, ``z_3, w_3``, then ``θ̇_s`` and ``u_d`` — all inside one controller
output; the inverse (an actuator block) then computes ``v``, ``ω`` and its law, and the
plant receives ``u = N(v)``.

The controller publishes the adaptation signal of an actuator inverse, ``dV_du = z_3 β_0``
(the coefficient of ``u − u_d`` in ``dV/dt``, 10.145), declared in ``adaptation_signals``.

A plant-specific subclass may override :meth:`BacksteppingARC.evaluate` with hand-derived
partials of the same recursion (cheaper per evaluation in long runs).
"""
from __future__ import annotations

import math
from typing import Optional

import torch

from ..actuators.adaptive_inverse import ADAPTATION_SIGNAL
from ..errors import ConfigError
from ..registry import register
from .backstepping import BacksteppingARC

Tensor = torch.Tensor


def f_s(theta_s: Tensor, M_s: float, f0: float, sigma0: float) -> Tensor:
    """Smooth parameter modification (10.139), (B, 1).

    ``f_s = 0`` for ``‖θ_s‖ <= M_s``, ``f_0 (1 − exp(−σ_0 (‖θ_s‖ − M_s)²))`` beyond; ``C¹``.
    The norm is ``sqrt(‖θ_s‖² + 1e−18)`` so its derivative stays finite at ``θ_s = 0`` (sheet §6);
    the branch is taken on the clamp ``max(‖θ_s‖ − M_s, 0)``, whose square is ``C¹``.
    """
    nrm = torch.sqrt((theta_s * theta_s).sum(-1, keepdim=True) + 1e-18)
    d = torch.clamp(nrm - M_s, min=0.0)
    return f0 * (1.0 - torch.exp(-sigma0 * d * d))


class SmoothModification:
    """``m(θ_s) = f_s(θ_s) θ_s`` (10.139) as the ``modification`` plug-in of ``BacksteppingARC``.

    Parameters
    ----------
    M_s : float
        Known bound ``M_s > ‖θ_s*‖`` (Assumption A2).
    f0, sigma0 : float
        ``f_0 > 0``, ``σ_0 > 0``.
    """

    def __init__(self, M_s: float, f0: float = 1.0, sigma0: float = 1.0):
        for name, v in (("M_s", M_s), ("f0", f0), ("sigma0", sigma0)):
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise ConfigError(f"controller.{name}", f"expected a number > 0, got {v!r}") from None
            if not (fv > 0 and math.isfinite(fv)):
                raise ConfigError(f"controller.{name}", f"must be > 0, got {v!r}")
        self.M_s, self.f0, self.sigma0 = float(M_s), float(f0), float(sigma0)

    def f_s(self, theta_s: Tensor) -> Tensor:
        """(10.139) (B, 1)."""
        return f_s(theta_s, self.M_s, self.f0, self.sigma0)

    def __call__(self, theta_s: Tensor) -> Tensor:
        return self.f_s(theta_s) * theta_s

    def __repr__(self) -> str:
        return f"SmoothModification(M_s={self.M_s}, f0={self.f0}, sigma0={self.sigma0})"


@register("controller", "tao_backstepping")
class TaoBackstepping(BacksteppingARC):
    """Tao's adaptive backstepping for the parametric-strict-feedback plant (10.130), any ``n`` (the
    sheet's design is ``n = 3``).

    Parameters
    ----------
    c : array (n,) or (B, n)
        Gains ``c_1..c_n > 0``.
    Gamma_s : scalar, (p,), (p, p) or (B, p, p)
        Adaptation gain ``Γ_s = Γ_sᵀ > 0`` of (10.142).
    M_s, f0, sigma0 : float
        Modification (10.139).  ``M_s = None`` switches it off (``f_s ≡ 0``: plain tuning functions).
    theta0 : array (p,) or (B, p)
        ``θ_s(0)`` (zeros).
    model : object, optional
        Known part of the plant (default: the loop's plant).

    Reads the reference as ``(r, ṙ, …, r^{(n)})`` (e.g. ``SineWithDerivatives(order=n)``).

    Signals: those of :class:`BacksteppingARC` (``u`` = ``u_d``, ``e`` = ``z_1``, ``z``,
    ``tau``, ``sigma_u`` = ``β_0`` …) and ``dV_du`` (B, 1) = ``z_n β_0``.
    """

    #: signals an adaptive actuator inverse may adapt from
    adaptation_signals = (ADAPTATION_SIGNAL,)

    def __init__(self, c, Gamma_s, M_s: Optional[float] = 2.0, f0: float = 1.0, sigma0: float = 1.0, theta0=None,
                 model=None):
        self.smooth_modification = None if M_s is None else SmoothModification(M_s, f0, sigma0)
        super().__init__(k=c, eps=torch.ones_like(torch.as_tensor(c, dtype=torch.float64)), Gamma=Gamma_s,
                         theta0=theta0, beta=None, trajectory_init=False, mode="AC",
                         modification=self.smooth_modification, model=model)

    @property
    def c(self) -> Tensor:
        """Gains ``c_j`` ``(1|B, n)`` (BacksteppingARC's ``k``)."""
        return self.k

    @property
    def Gamma_s(self) -> Tensor:
        return self.Gamma

    def output(self, t, s, sig):
        out = super().output(t, s, sig)
        out[ADAPTATION_SIGNAL] = (out["z"][:, -1] * out["sigma_u"]).unsqueeze(1)
        return out

    def describe(self) -> dict:
        d = super().describe()
        d["modification"] = repr(self.smooth_modification)
        return d
