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

``partials="closed_form"`` (only for the proposed example :class:`~neuroadapt.plants.tao_plants.TaoExample`)
replaces the nested ``torch.func.grad`` of the recursion by the hand-derived partials of
``α_1`` and ``α_2`` for that plant (:meth:`TaoBackstepping.evaluate_closed_form`): the same
control law, several times cheaper per evaluation (long runs).  ``tests/test_tao2001.py``
checks it against the autodiff recursion at random states (``u_d``, ``τ``, ``z`` and every
partial to round-off, ``f_s`` active or not, per-member gains, a full ``Γ_s``).  The default is
``"autodiff"``.
"""
from __future__ import annotations

import math
from typing import Optional

import torch

from ..actuators.adaptive_inverse import ADAPTATION_SIGNAL
from ..errors import BuildError, ConfigError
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
        Known part of the plant (default: the loop's plant, e.g. :class:`~neuroadapt.plants.tao_plants.TaoExample`).

    partials : {"autodiff", "closed_form"}
        How the partials of ``α_1, α_2`` are obtained: ``torch.func`` through the recursion of
        ``BacksteppingARC`` (default, any plant of the class), or the closed forms for
        :class:`~neuroadapt.plants.tao_plants.TaoExample` (``n = 3``, ``p = 2``; checked at bind).

    Reads the reference as ``(r, ṙ, …, r^{(n)})`` (e.g. ``SineWithDerivatives(order=n)``).

    Signals: those of :class:`BacksteppingARC` (``u`` = ``u_d``, ``e`` = ``z_1``, ``z``,
    ``tau``, ``sigma_u`` = ``β_0`` …) and ``dV_du`` (B, 1) = ``z_n β_0``.
    """

    #: signals an adaptive actuator inverse may adapt from
    adaptation_signals = (ADAPTATION_SIGNAL,)

    PARTIALS = ("autodiff", "closed_form")

    def __init__(self, c, Gamma_s, M_s: Optional[float] = 2.0, f0: float = 1.0, sigma0: float = 1.0, theta0=None,
                 model=None, partials: str = "autodiff"):
        self.smooth_modification = None if M_s is None else SmoothModification(M_s, f0, sigma0)
        if partials not in self.PARTIALS:
            raise ConfigError("controller.partials", f"one of {self.PARTIALS}, got {partials!r}")
        self.partials = partials
        super().__init__(k=c, eps=torch.ones_like(torch.as_tensor(c, dtype=torch.float64)), Gamma=Gamma_s,
                         theta0=theta0, beta=None, trajectory_init=False, mode="AC",
                         modification=self.smooth_modification, model=model)

    def bind(self, loop):
        super().bind(loop)
        if self.partials == "closed_form":
            from ..plants.tao_plants import TaoExample
            if not isinstance(self.model, TaoExample):
                raise BuildError(f"controller.partials='closed_form' holds for the TaoExample plant only; the model "
                                 f"is {type(self.model).__name__} (use partials='autodiff')")

    def evaluate(self, t, x, theta_hat, Xd):
        if self.partials == "closed_form":
            return self.evaluate_closed_form(t, x, theta_hat, Xd)
        return super().evaluate(t, x, theta_hat, Xd)

    def evaluate_closed_form(self, t, x, theta_hat, Xd):
        """``(u_d, aux)`` of (10.131)–(10.141) for :class:`~neuroadapt.plants.tao_plants.TaoExample`, with the
        partials of ``α_1`` and ``α_2`` in closed form (same law as the autodiff recursion).

        With ``φ_1 = (x_1², 0)``, ``φ_2 = (0, sin x_2)``, ``φ_3 = (0, x_3)``, ``φ_0 = −x_1 + x_2 cos x_1``,
        ``β_0 = 1 + 0.5 cos x_1``, ``θ̂ = (a, b)`` and ``v = Γ_s(τ_2 − f_s θ̂)``::

            α_1 = ṙ − a x_1² − c_1 z_1,    ∂α_1/∂x_1 = −2a x_1 − c_1,   ∂α_1/∂θ̂ = (−x_1², 0)
            ω_2 = ((2a x_1 + c_1) x_1², sin x_2),   τ_2 = (z_1 x_1² + z_2 ω_2a, z_2 sin x_2)
            α_2 = c_1 ṙ + r̈ + ∂α_1/∂x_1 x_2 − θ̂ᵀω_2 − z_1 − c_2 z_2 − x_1² v_1

        and the partials of ``α_2`` by the chain rule through ``z_1, z_2, ω_2, τ_2, f_s``.  ``aux`` has
        ``z``, ``tau``, ``theta_pi``, ``h`` (zeros), ``phi``, ``phi0`` and the partials of ``α_2``
        (``dalpha_dx``, ``dalpha_dtheta``, ``dalpha_dxd``, ``dalpha_dt_explicit``), as ``_alpha(3, …)``.
        """
        c = self._consts(x.dtype)
        k = c["k"]
        c1, c2, c3 = k[:, 0], k[:, 1], k[:, 2]
        x1, x2, x3 = x[:, 0], x[:, 1], x[:, 2]
        th = theta_hat
        a, b = th[:, 0], th[:, 1]
        r0, r1, r2, r3 = Xd[:, 0], Xd[:, 1], Xd[:, 2], Xd[:, 3]
        x1s = x1 * x1
        s2, co2 = torch.sin(x2), torch.cos(x2)
        # step 1
        z1 = x1 - r0
        A1x1 = -2.0 * a * x1 - c1
        al1 = r1 - a * x1s - c1 * z1
        # step 2: z2 and its partials (x1, x2, a, r0, r1)
        z2 = x2 - al1
        z2_x1, z2_a, z2_r0 = -A1x1, x1s, -c1
        w2a = (2.0 * a * x1 + c1) * x1s
        w2a_x1 = 6.0 * a * x1s + 2.0 * c1 * x1
        w2a_a = 2.0 * x1s * x1
        ta = z1 * x1s + z2 * w2a
        tb = z2 * s2
        ta_x1 = x1s + 2.0 * z1 * x1 + z2_x1 * w2a + z2 * w2a_x1
        ta_x2 = w2a
        ta_a = z2_a * w2a + z2 * w2a_a
        ta_r0 = -x1s + z2_r0 * w2a
        ta_r1 = -w2a
        tb_x1 = z2_x1 * s2
        tb_x2 = s2 + z2 * co2
        tb_a = z2_a * s2
        tb_r0 = z2_r0 * s2
        tb_r1 = -s2
        # modification m = f_s θ̂ and its Jacobian
        mod = self.smooth_modification
        if mod is None:
            fs = torch.zeros_like(a)
            fa = fb = fs
        else:
            nrm = torch.sqrt(a * a + b * b + 1e-18)
            d = torch.clamp(nrm - mod.M_s, min=0.0)
            ex = torch.exp(-mod.sigma0 * d * d)
            fs = mod.f0 * (1.0 - ex)
            g = 2.0 * mod.f0 * mod.sigma0 * d * ex / nrm  # ∂f_s/∂θ̂ = g θ̂
            fa, fb = g * a, g * b
        ea, eb = ta - fs * a, tb - fs * b
        # v = Γ_s (τ_2 − f_s θ̂): only its first row enters α_2 (∂α_1/∂θ̂ = (−x_1², 0))
        G = c["G"]
        if c["G_diag"] is not None:
            g00, g01 = c["G_diag"][:, 0], torch.zeros_like(c["G_diag"][:, 0])
        else:
            g00, g01 = G[:, 0, 0], G[:, 0, 1]
        v0 = g00 * ea + g01 * eb
        v0_x1 = g00 * ta_x1 + g01 * tb_x1
        v0_x2 = g00 * ta_x2 + g01 * tb_x2
        v0_a = g00 * (ta_a - fa * a - fs) + g01 * (tb_a - fa * b)
        v0_b = g00 * (-fb * a) + g01 * (-fb * b - fs)
        v0_r0 = g00 * ta_r0 + g01 * tb_r0
        v0_r1 = g00 * ta_r1 + g01 * tb_r1
        al2 = c1 * r1 + r2 + A1x1 * x2 - a * w2a - b * s2 - z1 - c2 * z2 - x1s * v0
        A2x1 = -2.0 * a * x2 - a * w2a_x1 - 1.0 - c2 * z2_x1 - 2.0 * x1 * v0 - x1s * v0_x1
        A2x2 = A1x1 - b * co2 - c2 - x1s * v0_x2
        A2a = -2.0 * x1 * x2 - w2a - a * w2a_a - c2 * z2_a - x1s * v0_a
        A2b = -s2 - x1s * v0_b
        A2r0 = 1.0 - c2 * z2_r0 - x1s * v0_r0
        A2r1 = c1 + c2 - x1s * v0_r1
        zero = torch.zeros_like(x1)
        # step 3 (10.141): u_d
        z3 = x3 - al2
        w3a = -A2x1 * x1s
        w3b = x3 - A2x2 * s2
        t3a, t3b = ta + z3 * w3a, tb + z3 * w3b
        dadt = A2r0 * r1 + A2r1 * r2 + r3
        phi0 = -x1 + x2 * torch.cos(x1)
        al3 = (dadt + A2x1 * x2 + A2x2 * x3 - a * w3a - b * w3b - z2 - c3 * z3 - phi0)
        A2th = torch.stack([A2a, A2b], dim=1)
        v3 = torch.stack([t3a - fs * a, t3b - fs * b], dim=1)
        al3 = al3 + (A2th * self._apply_gamma(c, v3)).sum(-1)
        # p_2 Γ_s ω_3 with p_2 = z_2 ∂α_1/∂θ̂ = (−z_2 x_1², 0)
        pvec = torch.stack([-z2 * x1s, zero], dim=1)
        w3 = torch.stack([w3a, w3b], dim=1)
        al3 = al3 + (pvec * self._apply_gamma(c, w3)).sum(-1)
        beta0 = 1.0 + 0.5 * torch.cos(x1)
        B = x.shape[0]
        aux = {"z": torch.stack([z1, z2, z3], dim=1), "tau": torch.stack([t3a, t3b], dim=1), "theta_pi": th,
               "h": torch.zeros(B, 3, dtype=x.dtype), "pvec": pvec + z3.unsqueeze(1) * A2th,
               "dalpha_dx": torch.stack([A2x1, A2x2, zero], dim=1), "dalpha_dtheta": A2th,
               "dalpha_dxd": torch.stack([A2r0, A2r1, torch.ones_like(x1), zero], dim=1),
               "dalpha_dt_explicit": zero, "alpha": torch.stack([al1, al2, al3], dim=1)}
        return al3 / beta0, aux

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
