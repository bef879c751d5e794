"""Indirect MRAC: a series-parallel identifier of ``A``, ``Λ`` (and ``Θ``) and certainty-equivalence gains.

Lavretsky & Wise, *Robust and Adaptive Control* (2013), §10.2 (indirect MRAC with a
series-parallel state predictor); the "indirect" option of Simulink's MRAC block.

    plant        dx/dt = A x + B₀ Λ u + B₀ Ψ*ᵀ φ(x),   A, Λ = diag(λ) > 0 and Ψ* = ΛΘ* unknown, B₀ known
    identifier   dx̂/dt = A_m (x̂ − x) + Â x + B₀ (λ̂ ⊙ u + Ψ̂ᵀ φ(x))
    laws         dÂ/dt = −Γ_A Π P x̃ xᵀ,   dλ̂/dt = Proj_[λ_min, λ_max](−Γ_λ (B₀ᵀ P x̃) ⊙ u),
                 dΨ̂/dt = law(Ψ̂, φ, e = x − x̂)    (the gradient term: −Γ φ x̃ᵀ P B₀)
    control      u = λ̂⁻¹ ⊙ [B₀⁺ (A_m − Â) x + B₀⁺ B_m r − Ψ̂ᵀ φ(x)]

with ``x̃ = x̂ − x``.  The identifier error obeys ``dx̃/dt = A_m x̃ + ΔA x + B₀ (Δλ ⊙ u + ΔΨᵀφ)``, so
``V = x̃ᵀPx̃ + tr(ΔAᵀΓ_A⁻¹ΔA) + Δλᵀ Γ_λ⁻¹ Δλ + tr(ΔΨᵀΓ⁻¹ΔΨ)`` has ``dV/dt = −x̃ᵀQx̃`` (the
projection keeps ``λ̂ ≥ λ_min > 0``, so the division is always defined).

``structure = "matched"`` (default) assumes ``A − A_m`` lies in the range of ``B₀`` (the
matching condition of MRAC) and keeps ``Â − A_m`` there: ``Π = B₀B₀⁺`` in the ``Â`` law.  Then the
certainty-equivalence control makes the identifier exactly the reference model,
``dx̂/dt = A_m x̂ + B_m r``, so ``x̂ − x_m`` decays with ``A_m`` and the tracking error is the
identifier error, ``x − x_m → −x̃ → 0``.  ``structure = "full"`` identifies all of ``A`` (``Π = I``);
then only the part of ``A_m − Â`` in the range of ``B₀`` is compensated.
"""
from __future__ import annotations

from typing import Optional

import torch

from .._validate import as_tensor, positive
from ..approximators.base import Approximator
from ..errors import BuildError, ConfigError
from ..laws.base import AdaptiveLaw
from ..registry import register
from ..sim.block import StateDecl
from .base import Controller
from .linear import reference_setup

STRUCTURES = ("matched", "full")


@register("controller", "indirect_mrac")
class IndirectMRAC(Controller):
    """Indirect MRAC (see the module docstring).

    Parameters
    ----------
    Gamma_A, Gamma_lambda : float
        Identifier gains of ``Â`` and ``λ̂`` (> 0).
    law : AdaptiveLaw, optional
        Law of ``Ψ̂`` (needs ``network``).
    network : Approximator, optional
        Features ``φ(x)`` of the matched uncertainty; none: a linear plant.
    Q : (n, n), optional
        Lyapunov weight (identity).
    lambda_min : float
        Lower bound of the projection of ``λ̂`` (> 0).
    lambda_max : float, optional
        Upper bound (none: unbounded above).
    A0 : (n, n), optional
        Initial ``Â`` (the plant's nominal ``A``).
    lambda0 : float or (p,)
        Initial ``λ̂`` (1).
    x_pred0 : (n,), optional
        Initial ``x̂`` (the plant's ``x0``).
    structure : {"matched", "full"}

    States: ``A_hat`` (n, n), ``lam`` (p,), ``x_pred`` (n,), and ``Theta`` (``Ψ̂``, (m, p)) with a network.
    Signals written: ``u``, ``e`` (``x − x_m``), ``u_ad`` (``Ψ̂ᵀφ``), ``phi``, ``x_tilde`` (``x̂ − x``).
    The loop's input matrix ``B₀`` is the plant's nominal ``B``.
    """

    def __init__(self, Gamma_A: float = 1.0, Gamma_lambda: float = 1.0, law: Optional[AdaptiveLaw] = None,
                 network: Optional[Approximator] = None, Q=None, lambda_min: float = 0.1,
                 lambda_max: Optional[float] = None, A0=None, lambda0=1.0, x_pred0=None, structure: str = "matched"):
        super().__init__()
        if (law is None) != (network is None):
            raise ConfigError("law", "the uncertainty estimate needs both a network and a law (or neither)")
        if network is not None and not isinstance(network, Approximator):
            raise ConfigError("network", f"expected an Approximator, got {type(network).__name__}")
        if law is not None and not isinstance(law, AdaptiveLaw):
            raise ConfigError("law", f"expected an AdaptiveLaw, got {type(law).__name__}")
        if structure not in STRUCTURES:
            raise ConfigError("controller.structure", f"must be one of {STRUCTURES}, got {structure!r}")
        self.Gamma_A = positive(Gamma_A, "controller.Gamma_A")
        self.Gamma_lambda = positive(Gamma_lambda, "controller.Gamma_lambda")
        self.lambda_min = positive(lambda_min, "controller.lambda_min")
        self.lambda_max = float("inf") if lambda_max is None else positive(lambda_max, "controller.lambda_max")
        if self.lambda_max <= self.lambda_min:
            raise ConfigError("controller.lambda_max", f"must exceed lambda_min = {self.lambda_min}, got {lambda_max!r}")
        lam0 = as_tensor(lambda0, "controller.lambda0").reshape(-1)
        if bool(((lam0 < self.lambda_min) | (lam0 > self.lambda_max)).any()):
            raise ConfigError("controller.lambda0", f"must lie in [lambda_min, lambda_max] = [{self.lambda_min}, "
                                                    f"{self.lambda_max}], got {lam0.tolist()}")
        self.network, self.law, self.structure = network, law, structure
        self._lam0 = lam0
        self._Q = None if Q is None else as_tensor(Q, "controller.Q", ndim=2)
        self._A0 = None if A0 is None else as_tensor(A0, "controller.A0", ndim=2)
        self._xp0 = None if x_pred0 is None else as_tensor(x_pred0, "controller.x_pred0")

    has_exact_update = True  # re-imposes the λ̂ bounds (and a law's projection) after each step

    def bind(self, loop):
        plant = loop.plant
        A, B0, A_m, B_m, Q, P = reference_setup(loop, "indirect_mrac", self._Q)
        n, p = B0.shape
        B0p = torch.linalg.pinv(B0)
        Pi = B0 @ B0p if self.structure == "matched" else torch.eye(n, dtype=torch.float64)
        A0 = A if self._A0 is None else self._A0
        if A0.shape != (n, n):
            raise ConfigError("controller.A0", f"must be ({n}, {n}), got {tuple(A0.shape)}")
        if self.structure == "matched":
            res = ((torch.eye(n, dtype=torch.float64) - Pi) @ (A0 - A_m)).abs().max().item()
            if res > 1e-9:
                raise BuildError(f"controller.A0: A0 - A_m is not in the range of B (residual {res:.3g}); "
                                 f"structure 'matched' needs it (or use structure: full)")
        if ((torch.eye(n, dtype=torch.float64) - B0 @ B0p) @ B_m).abs().max().item() > 1e-9:
            raise BuildError(f"ref_model.B_m = {B_m.tolist()} is not in the range of the plant's B = {B0.tolist()}")
        if self._lam0.numel() not in (1, p):
            raise ConfigError("controller.lambda0", f"expected 1 or {p} values, got {self._lam0.numel()}")
        xp0 = plant.x0.clone() if self._xp0 is None else self._xp0
        for name, v in (("P", P), ("Q", Q), ("A_c", A_m.clone()), ("B_m", B_m.clone()), ("B", B0.clone()),
                        ("B_pinv", B0p), ("Pi", Pi), ("A0", A0.clone()), ("lam0", self._lam0.expand(p).clone()),
                        ("x_pred0", xp0)):
            self.register_buffer(name, v)
        self.n, self.n_out = n, p
        if self.network is not None:
            if self.network.n_inputs != n:
                raise ConfigError("network", f"network input size {self.network.n_inputs} != plant state size {n}")
            self.law.bind({"P": P, "B": B0, "A_c": A_m, "Q": Q}, {"e", "x", "x_m", "r"}, self.network.n_features, p,
                          owner="IndirectMRAC")

    def state_decl(self):
        d = {"A_hat": StateDecl((self.n, self.n)), "lam": StateDecl((self.n_out,)), "x_pred": StateDecl((self.n,))}
        if self.network is not None:
            d["Theta"] = StateDecl((self.network.n_features, self.n_out))
        return d

    def initial_state(self, batch, dtype, device):
        z = dict(dtype=dtype, device=device)
        s = {"A_hat": self.A0.to(**z), "lam": self.lam0.to(**z), "x_pred": self.x_pred0.to(**z)}
        if self.network is not None:
            s["Theta"] = torch.zeros(self.network.n_features, self.n_out, **z)
        return s

    def gains(self, A_hat):
        """Certainty-equivalence gains before the division by λ̂: ``B₀⁺(A_m − Â)`` (B, p, n), ``B₀⁺B_m`` (p, q)."""
        return self.B_pinv @ (self.A_c - A_hat), self.B_pinv @ self.B_m

    def output(self, t, s, sig):
        x = self.measurement(sig)
        Kx, Kr = self.gains(s["A_hat"])
        v = torch.einsum("bpn,bn->bp", Kx, x) + sig["r"] @ Kr.T
        out = {"e": x - sig["x_m"], "x_tilde": s["x_pred"] - x}
        if self.network is not None:
            phi = self.network.features(x)
            u_ad = torch.einsum("bm,bmp->bp", phi, s["Theta"])
            v = v - u_ad
            out.update(phi=phi, u_ad=u_ad)
        out["u"] = v / s["lam"]
        return out

    def derivative(self, t, s, sig):
        x = self.measurement(sig)
        u = sig["u_cmd"]
        xt = sig["x_tilde"]
        A_hat, lam = s["A_hat"], s["lam"]
        Pxt = xt @ self.P  # (B, n): (P x̃)ᵀ
        drive = lam * u
        if self.network is not None:
            drive = drive + sig["u_ad"]
        d = {"x_pred": xt @ self.A_c.T + torch.einsum("bij,bj->bi", A_hat, x) + drive @ self.B.T,
             "A_hat": -self.Gamma_A * (Pxt @ self.Pi.T).unsqueeze(2) * x.unsqueeze(1)}
        dlam = -self.Gamma_lambda * (Pxt @ self.B) * u
        out_lo = (lam <= self.lambda_min) & (dlam < 0)
        out_hi = (lam >= self.lambda_max) & (dlam > 0)
        d["lam"] = torch.where(out_lo | out_hi, torch.zeros_like(dlam), dlam)
        if self.network is not None:
            d["Theta"] = self.law.rate(s["Theta"], sig["phi"], {"e": -xt, "x": x, "x_m": sig["x_m"], "r": sig["r"]})
        return d

    def exact_update(self, t, dt, s, sig):
        out = {"lam": s["lam"].clamp(min=self.lambda_min, max=self.lambda_max)}
        if self.network is not None:
            out["Theta"] = self.law.post_step(s["Theta"])
        return out
