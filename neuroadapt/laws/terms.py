"""Law terms: gradient (MRAC), σ-, e- and optimal control modification.

All in neuroadapt's convention ``e = x − x_m``, ``u = … − Θᵀ Φ`` (see
:mod:`neuroadapt.laws.base`); each docstring gives the paper's form too.
Shapes: ``Theta (B, m, p)``, ``Phi (B, m)``, ``ctx["e"] (B, n)``, ``ctx["ePB"] (B, p)``;
each term returns ``(B, m, p)``, to be scaled by Γ.
"""
from __future__ import annotations

import torch

from .._validate import as_tensor, check_pd
from ..errors import ConfigError
from ..registry import register
from .base import LawTerm, per_member


def _outer(Phi, row):
    """``Φ rowᵀ``: ``(B, m)``, ``(B, p)`` -> ``(B, m, p)``."""
    return Phi.unsqueeze(2) * row.unsqueeze(1)


@register("law_term", "gradient")
class Gradient(LawTerm):
    """Standard MRAC gradient term: ``y = Φ eᵀ P B``.

    With ``Γ``: ``dΘ/dt = Γ Φ eᵀ P B`` — Nguyen, Krishnakumar & Boskovic (2008), eq. (16)
    with ν = 0, written there ``−Γ Φ eᵀPB`` for ``e = x_m − x``.  Lyapunov function
    ``V = eᵀPe + tr(Θ̃ᵀΓ⁻¹Θ̃)``, ``dV/dt = −eᵀQe`` for an exact parametrisation.
    """

    type_name = "gradient"
    requires = ("e", "P", "B")
    phi_direction = True

    def __call__(self, Theta, Phi, ctx):
        return _outer(Phi, ctx["ePB"])

    def phi_row(self, ctx, p):
        return ctx["ePB"], None


@register("law_term", "sigma")
class SigmaModification(LawTerm):
    """σ-modification (Ioannou & Kokotović 1983; Nguyen 2008 Table 1): ``y = −σ Θ``.

    Parameters
    ----------
    sigma : float or (B,)
        Leakage σ ≥ 0.
    """

    type_name = "sigma"

    def __init__(self, sigma):
        self.sigma = per_member(sigma, "law.terms.sigma")

    def __call__(self, Theta, Phi, ctx):
        return -self.sigma.to(Theta.dtype) * Theta

    def describe(self):
        return {"type": "sigma", "sigma": self.sigma.reshape(-1).tolist()}


@register("law_term", "emod")
class EModification(LawTerm):
    """e-modification (Narendra & Annaswamy 1987; Nguyen 2008 Table 1): ``y = −μ ‖eᵀPB‖ Θ``.

    Parameters
    ----------
    mu : float or (B,)
        Gain μ ≥ 0.
    """

    type_name = "emod"
    requires = ("e", "P", "B")

    def __init__(self, mu):
        self.mu = per_member(mu, "law.terms.mu")

    def __call__(self, Theta, Phi, ctx):
        nrm = torch.linalg.vector_norm(ctx["ePB"], dim=1).reshape(-1, 1, 1)
        return -self.mu.to(Theta.dtype) * nrm * Theta

    def describe(self):
        return {"type": "emod", "mu": self.mu.reshape(-1).tolist()}


@register("law_term", "ocm")
class OptimalControlModification(LawTerm):
    """Optimal control modification, Nguyen, Krishnakumar & Boskovic (2008), eq. (16)/(33).

    Paper (``e = x_m − x``): ``dΘ/dt = −Γ Φ (eᵀP − ν ΦᵀΘ BᵀP A_c⁻¹) B``.
    Here (``e = x − x_m``) the damping term alone is

        ``y = ν Φ (ΦᵀΘ) M``,  ``M = Bᵀ P A_c⁻¹ B``  (p × p),

    to be added to :class:`Gradient`.  ``sym(P A_c⁻¹) = −½ A_c⁻ᵀ Q A_c⁻¹ ≺ 0`` (eq. 41),
    so the term damps Θ in the directions excited by ``Φ Φᵀ`` only.

    Parameters
    ----------
    nu : float or (B,)
        Weight ν ≥ 0; ν = 0 is standard MRAC.
    exact : bool
        Make the law integrate its terms along ``ΓΦ`` (this one, the gradient, output weighting)
        exactly, with ``e`` and ``Φ`` frozen over a step (nguyen_ocm.md §2.5; see
        :class:`~neuroadapt.laws.AdaptiveLaw`).  Use it when the damping rate
        ``λ = ν ΦᵀΓΦ |M|`` times ``Δt`` approaches RK4's stability limit 2.78.
    """

    phi_direction = True

    type_name = "ocm"
    requires = ("P", "B", "A_c")

    def __init__(self, nu, exact: bool = False):
        self.nu = per_member(nu, "law.terms.nu")
        self.stiff = bool(exact)

    def bind(self, const, m, p):
        P, B, A_c = const["P"], const["B"], const["A_c"]
        self.M = B.T @ P @ torch.linalg.solve(A_c, B)  # Bᵀ P A_c⁻¹ B

    def __call__(self, Theta, Phi, ctx):
        w = torch.einsum("bm,bmp->bp", Phi, Theta)  # ΦᵀΘ  (B, p)
        return self.nu.to(Theta.dtype) * _outer(Phi, w @ self.M.to(Theta.dtype))

    def phi_row(self, ctx, p):
        return None, self.damping(p)

    def damping(self, p):
        return self.nu.reshape(-1, 1, 1) * self.M.unsqueeze(0)

    def describe(self):
        return {"type": "ocm", "nu": self.nu.reshape(-1).tolist(), "exact": self.stiff}


@register("law_term", "output_weighting")
class OutputWeighting(LawTerm):
    """Penalty on the adaptive signal, Nguyen 2008 eqs. (35)–(36): ``y = −Φ (ΦᵀΘ) R``.

    Eq. (35) is Gradient + OptimalControlModification + OutputWeighting; eq. (36) is
    Gradient + OutputWeighting.

    Parameters
    ----------
    R : float or (p, p)
        Symmetric positive definite weight.
    """

    type_name = "output_weighting"
    phi_direction = True

    def __init__(self, R):
        R = as_tensor(R, "law.terms.R")
        if R.ndim == 0:
            if R.item() <= 0:
                raise ConfigError("law.terms.R", f"must be > 0, got {R.item()!r}")
            R = R.reshape(1, 1)
        check_pd(R, "law.terms.R")
        self.R = R

    def bind(self, const, m, p):
        if self.R.shape == (1, 1) and p > 1:
            self.R = self.R * torch.eye(p, dtype=self.R.dtype)
        if self.R.shape != (p, p):
            raise ConfigError("law.terms.R", f"must be ({p}, {p}) for {p} output(s), got {tuple(self.R.shape)}")

    def __call__(self, Theta, Phi, ctx):
        w = torch.einsum("bm,bmp->bp", Phi, Theta)
        return -_outer(Phi, w @ self.R.to(Theta.dtype))

    def phi_row(self, ctx, p):
        return None, -self.R

    def damping(self, p):
        return -self.R

    def describe(self):
        return {"type": "output_weighting", "R": self.R.tolist()}
