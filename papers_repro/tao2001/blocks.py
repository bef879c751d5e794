"""Blocks of the Tao (2001), §10.8 reproduction: the proposed example plant, its backstepping
controller with closed-form partials, and the Lyapunov monitor of claim C3.

:class:`TaoExample` is the parametric-strict-feedback class (10.130)::

    ẋ_1 = x_2 + θ_s*ᵀφ_1(x_1)
    ẋ_2 = x_3 + θ_s*ᵀφ_2(x_1, x_2)
    ẋ_3 = φ_0(x) + θ_s*ᵀφ_3(x) + β_0(x) u,      u = N(v),   y = x_1

as :class:`~neuroadapt.plants.strict_feedback.SemiStrictFeedbackPlant` with ``n = 3``,
``Δ ≡ 0``, the known drift ``φ0 = (0, 0, φ_0)`` and the input gain ``σ = β_0``.  The
actuator nonlinearity ``N`` is not part of the plant: it is an actuator block of the loop
(:mod:`neuroadapt.actuators`), so the plant reads the actuator output ``u`` as ``u_plant``.

:class:`TaoExampleBackstepping` with ``partials="closed_form"`` replaces the nested
``torch.func.grad`` of the recursion by the hand-derived partials of ``α_1`` and ``α_2`` for that
plant: the same control law, several times cheaper per evaluation (long runs).
``tests/test_tao2001.py`` checks it against the autodiff recursion at random states (``u_d``,
``τ``, ``z`` and every partial to round-off, ``f_s`` active or not, per-member gains, a full
``Γ_s``).  The default is ``"autodiff"``.

Importing this module registers ``tao_example`` (plant) and ``tao_example_backstepping``
(controller).
"""
from __future__ import annotations

from typing import Optional

import torch

from neuroadapt.actuators import inverse_error
from neuroadapt.controllers.tao_backstepping import TaoBackstepping
from neuroadapt.errors import BuildError, ConfigError
from neuroadapt.plants.strict_feedback import SemiStrictFeedbackPlant
from neuroadapt.registry import register
from neuroadapt.sim.block import Block, StateDecl

Tensor = torch.Tensor


@register("plant", "tao_example")
class TaoExample(SemiStrictFeedbackPlant):
    """The proposed example of tao_deadzone_inverse.md §3 (``n_s = 2``)::

        ẋ_1 = x_2 + 0.5 x_1²
        ẋ_2 = x_3 − sin x_2
        ẋ_3 = −x_1 + x_2 cos x_1 − x_3 + (1 + 0.5 cos x_1) u

    ``θ_s* = (0.5, −1)``, ``φ_1 = (x_1², 0)``, ``φ_2 = (0, sin x_2)``, ``φ_3 = (0, x_3)``,
    ``φ_0 = −x_1 + x_2 cos x_1``, ``β_0 = 1 + 0.5 cos x_1 ∈ [0.5, 1.5]`` (Assumption A4 with
    ``b_1 = 0.4``, ``b_2 = 1.6``).  Proposed, not from the source: the example of Tian & Tao
    (1996) could not be located.

    Parameters
    ----------
    theta : array (2,) or (B, 2)
        True ``θ_s*`` (default (0.5, −1)).
    x0 : array (3,) or (B, 3)
        Initial state (default 0).
    """

    THETA_S = (0.5, -1.0)

    def __init__(self, theta=THETA_S, x0=(0.0, 0.0, 0.0)):
        super().__init__(3, 2, theta, self._phi_fn, sigma=self._beta0_fn, phi0=self._phi0_fn, x0=x0)

    @staticmethod
    def _phi_fn(t: Tensor, x: Tensor) -> Tensor:
        """``[φ_1; φ_2; φ_3]`` (B, 3, 2) (written with few operations: it is differentiated twice)."""
        x1 = x[:, 0]
        z = torch.zeros_like(x1)
        return torch.stack([x1 * x1, z, z, torch.sin(x[:, 1]), z, x[:, 2]], dim=1).reshape(-1, 3, 2)

    @staticmethod
    def _phi0_fn(t: Tensor, x: Tensor) -> Tensor:
        """Known drift ``(0, 0, φ_0)`` (B, 3), ``φ_0 = −x_1 + x_2 cos x_1``."""
        z = torch.zeros_like(x[:, 0])
        return torch.stack([z, z, -x[:, 0] + x[:, 1] * torch.cos(x[:, 0])], dim=1)

    @staticmethod
    def _beta0_fn(t: Tensor, x: Tensor) -> Tensor:
        """Input gain ``β_0 = 1 + 0.5 cos x_1`` (B,)."""
        return 1.0 + 0.5 * torch.cos(x[:, 0])

    def f(self, t, x, u):
        """(10.130) for this example written out (the generic ``SemiStrictFeedbackPlant.f``, same values)."""
        B = x.shape[0]
        th = self.theta.to(x).expand(B, 2)
        x1, x2, x3 = x[:, 0], x[:, 1], x[:, 2]
        tb = th[:, 1]
        d3 = self._beta0_fn(t, x) * u.reshape(B) + (tb * x3 + (-x1 + x2 * torch.cos(x1)))
        out = torch.stack([x2 + th[:, 0] * (x1 * x1), x3 + tb * torch.sin(x2), d3], dim=1)
        if self._Delta is not None:
            out = out + self._Delta(t, x)
        return out

    def beta0(self, x: Tensor) -> Tensor:
        """``β_0(x)`` (B,)."""
        return self._beta0_fn(None, x)


@register("controller", "tao_example_backstepping")
class TaoExampleBackstepping(TaoBackstepping):
    """:class:`~neuroadapt.controllers.tao_backstepping.TaoBackstepping` for :class:`TaoExample`,
    with the partials of ``α_1, α_2`` from ``torch.func`` or in closed form.

    Parameters
    ----------
    c, Gamma_s, M_s, f0, sigma0, theta0, model
        As for :class:`~neuroadapt.controllers.tao_backstepping.TaoBackstepping`.
    partials : {"autodiff", "closed_form"}
        How the partials of ``α_1, α_2`` are obtained: ``torch.func`` through the recursion of
        ``BacksteppingARC`` (default), or the closed forms for :class:`TaoExample` (``n = 3``,
        ``p = 2``; checked at bind).
    """

    PARTIALS = ("autodiff", "closed_form")

    def __init__(self, c, Gamma_s, M_s: Optional[float] = 2.0, f0: float = 1.0, sigma0: float = 1.0, theta0=None,
                 model=None, partials: str = "autodiff"):
        if partials not in self.PARTIALS:
            raise ConfigError("controller.partials", f"one of {self.PARTIALS}, got {partials!r}")
        self.partials = partials
        super().__init__(c, Gamma_s, M_s=M_s, f0=f0, sigma0=sigma0, theta0=theta0, model=model)

    def bind(self, loop):
        super().bind(loop)
        if self.partials == "closed_form":
            if not isinstance(self.model, TaoExample):
                raise BuildError(f"controller.partials='closed_form' holds for the TaoExample plant only; the model "
                                 f"is {type(self.model).__name__} (use partials='autodiff')")

    def evaluate(self, t, x, theta_hat, Xd):
        if self.partials == "closed_form":
            return self.evaluate_closed_form(t, x, theta_hat, Xd)
        return super().evaluate(t, x, theta_hat, Xd)

    def evaluate_closed_form(self, t, x, theta_hat, Xd):
        """``(u_d, aux)`` of (10.131)–(10.141) for :class:`TaoExample`, with the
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


class LyapunovMonitor(Block):
    """Diagnostic block after the dead zone: ``d_n`` and ``I(t) = ∫ z_3 β_0 d_n dt`` (claim C3).

    ``d_n`` (10.11) from the true dead-zone parameters, the inverse's ``v``, ``χ̂`` and ``u_d``.
    Reads ``u_d``, ``v``, ``chi_hat``, ``dV_du``; passes ``u_plant`` through.  State ``I`` (1,).
    """

    def __init__(self, m_r, m_l, b_r, b_l):
        super().__init__()
        self.p = (float(m_r), float(m_l), float(b_r), float(b_l))

    def state_decl(self):
        return {"I": StateDecl((1,))}

    def initial_state(self, batch, dtype, device):
        return {"I": torch.zeros(batch, 1, dtype=dtype, device=device)}

    def output(self, t, s, sig):
        m_r, m_l, b_r, b_l = self.p
        ch = sig["chi_hat"]
        d_n = inverse_error(sig["v"], sig["u_d"], ch[:, :1], ch[:, 1:], m_r, m_l, b_r, b_l)
        return {"d_n": d_n, "u_minus_ud": sig["u_plant"] - sig["u_d"]}

    def derivative(self, t, s, sig):
        return {"I": sig["dV_du"] * sig["d_n"]}
