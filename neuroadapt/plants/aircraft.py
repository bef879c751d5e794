"""Stand-in transport-aircraft angular-rate model with a wing-damage model.

Nguyen, Krishnakumar & Boskovic (2008), Section III, simulate a Generic Transport Model
(GTM) with 25 % of the left wing lost, through the reduced-order rate model (eq. 94)

    dx/dt = A x + B u + G z + f(x, u, z),   f = ΔA x + ΔB u + ΔG z       (94–95)

with ``x = [p, q, r]`` (rad/s), ``u = [δ_a, δ_e, δ_r]`` (rad), ``z`` the "trim state".  The
paper's matrices are not published.  :class:`TransportRateModel` uses the stand-in of
``nguyen_ocm.md`` §4.5: the NASA GTM T2 (5.5 %-scale) rate model linearised at level flight,
α₀ = 3°, V = 170.7 ft/s, with the public "case 4" damage data (outboard ≈25 % semispan of the
left wing lost, left aileron missing, asymmetric lift).  ``z = [α, β]`` (the throttle column is
omitted) are perturbations from trim, propagated by small-perturbation kinematics

    dα/dt = q + Z_α α,    dβ/dt = p sin α₀ − r cos α₀ + Y_β β.

States ``[p, q, r, α, β]`` (rad/s, rad); inputs ``[δ_a, δ_e, δ_r]`` (rad, database signs:
positive δ_a gives negative roll acceleration).  The static trim bias of the damaged aircraft
(≈ −11.8 rad/s² of roll acceleration) is taken as trimmed out and not simulated.
"""
from __future__ import annotations

import math
from typing import Tuple

import torch

from .._validate import as_tensor
from ..errors import ConfigError
from ..registry import register
from .base import Plant

Tensor = torch.Tensor

#: Nominal (undamaged) T2 rate model at α₀ = 3° (nguyen_ocm.md §4.5), units rad, rad/s, rad/s².
A0 = [[-8.2761, -0.0222, 2.0944],
      [-0.0107, -4.4671, 0.0027],
      [-0.5380, -0.0011, -1.7715]]
B0 = [[-90.3026, -0.3624, 24.4321],
      [-0.1164, -72.9329, 0.0315],
      [-4.8253, -0.0178, -40.4410]]
G0 = [[-0.3152, -145.2575],
      [-63.4368, -0.1872],
      [-0.0155, 46.4634]]
#: Damage increments (case 4: left wing tip and left aileron lost).
DA = [[0.5709, 0.2807, 0.5504],
      [0.1019, -0.0197, -0.0282],
      [0.0057, 0.0256, -0.0644]]
DB = [[33.0318, 4.5823, 6.1873],
      [-3.1214, -0.3214, -0.2653],
      [1.7032, 0.4186, -1.7829]]
DG = [[-235.40, -22.03],
      [18.08, -0.19],
      [-18.22, 2.24]]
#: Kinematic coefficients (1/s): nominal, damaged.
Z_ALPHA = (-3.238, -2.899)
Y_BETA = (-0.655, -0.650)
#: Froude scale of the T2 model relative to the full-size GTM.
FROUDE_SCALE = 0.055


@register("plant", "transport_rates")
class TransportRateModel(Plant):
    """Damaged transport-aircraft angular-rate model, the stand-in for Nguyen 2008's GTM (eqs. 94–95).

    Parameters
    ----------
    damage : float or (B,)
        Fraction of the case-4 damage applied: 0 = intact aircraft, 1 = the full damage
        (default).  Scales ΔA, ΔB, ΔG and interpolates Z_α, Y_β.
    scale : {"model", "full"}
        ``"model"``: the 5.5 %-scale T2 numbers as published (default).  ``"full"``: Froude
        scaling to the full-size aircraft (time ×4.26: A, Z_α, Y_β ×0.2345; B, G ×0.055).
    alpha0_deg : float
        Trim angle of attack used by the β kinematics (degrees).
    x0 : (5,) or (B, 5), optional
        Initial ``[p, q, r, α, β]`` (zeros).

    Attributes
    ----------
    A, B, G : (1|B, 3, 3), (1|B, 3, 3), (1|B, 3, 2)
        True (damaged) rate-model matrices.
    A_nom, B_nom, G_nom : (3, 3), (3, 3), (3, 2)
        Intact-aircraft matrices, what a dynamic-inversion controller designs with.

    Notes
    -----
    ``f(x, u, z) = ΔA x + ΔB u + ΔG z`` of eq. (95) is :meth:`uncertainty`.
    """

    n_states = 5
    n_inputs = 3
    rate_index = (0, 1, 2)
    trim_index = (3, 4)

    def __init__(self, damage=1.0, scale: str = "model", alpha0_deg: float = 3.0, x0=None):
        super().__init__(x0)
        d = as_tensor(damage, "plant.damage")
        if d.ndim > 1 or (d < 0).any() or (d > 1).any():
            raise ConfigError("plant.damage", f"must be in [0, 1] (scalar or one per member), got {damage!r}")
        if scale not in ("model", "full"):
            raise ConfigError("plant.scale", f"must be 'model' or 'full', got {scale!r}")
        self.scale = scale
        kt, kb = (1.0, 1.0) if scale == "model" else (math.sqrt(FROUDE_SCALE), FROUDE_SCALE)
        f64 = dict(dtype=torch.float64)
        A0t, B0t, G0t = kt * torch.tensor(A0, **f64), kb * torch.tensor(B0, **f64), kb * torch.tensor(G0, **f64)
        dA, dB, dG = kt * torch.tensor(DA, **f64), kb * torch.tensor(DB, **f64), kb * torch.tensor(DG, **f64)
        dd = d.reshape(-1, 1, 1)
        self.register_buffer("damage", d.reshape(-1))
        self.register_buffer("A_nom", A0t)
        self.register_buffer("B_nom", B0t)
        self.register_buffer("G_nom", G0t)
        self.register_buffer("dA", dA)
        self.register_buffer("dB", dB)
        self.register_buffer("dG", dG)
        self.register_buffer("A", A0t + dd * dA)
        self.register_buffer("B", B0t + dd * dB)
        self.register_buffer("G", G0t + dd * dG)
        dv = d.reshape(-1)
        self.register_buffer("Z_alpha", kt * (Z_ALPHA[0] + dv * (Z_ALPHA[1] - Z_ALPHA[0])))
        self.register_buffer("Y_beta", kt * (Y_BETA[0] + dv * (Y_BETA[1] - Y_BETA[0])))
        a0 = math.radians(float(alpha0_deg))
        self.alpha0 = a0
        self.sin_a0, self.cos_a0 = math.sin(a0), math.cos(a0)

    # ------------------------------------------------------------------ model
    def _lin(self, dtype):
        """Cached ``(Fᵀ, Hᵀ)`` of ``dx/dt = F x + H u`` (the model is linear), per dtype."""
        c = self.__dict__.get("_lin_cache")
        if c is None or c[0] != dtype:
            nb = max(self.A.shape[0], self.Z_alpha.shape[0])
            F = torch.zeros(nb, 5, 5, dtype=torch.float64)
            F[:, :3, :3] = self.A
            F[:, :3, 3:] = self.G
            F[:, 3, 1] = 1.0
            F[:, 3, 3] = self.Z_alpha
            F[:, 4, 0] = self.sin_a0
            F[:, 4, 2] = -self.cos_a0
            F[:, 4, 4] = self.Y_beta
            H = torch.zeros(nb, 5, 3, dtype=torch.float64)
            H[:, :3] = self.B
            FT, HT = F.transpose(1, 2).to(dtype).contiguous(), H.transpose(1, 2).to(dtype).contiguous()
            if nb == 1:
                FT, HT = FT[0], HT[0]
            c = (dtype, FT, HT)
            self.__dict__["_lin_cache"] = c
        return c[1], c[2]

    def f(self, t, x, u):
        FT, HT = self._lin(x.dtype)
        if FT.ndim == 2:
            return x @ FT + u @ HT
        return torch.bmm(x.unsqueeze(1), FT).squeeze(1) + torch.bmm(u.unsqueeze(1), HT).squeeze(1)

    def uncertainty(self, x: Tensor, u: Tensor) -> Tensor:
        """``f(x, u, z) = d (ΔA x + ΔB u + ΔG z)`` (eq. 95), ``(B, 3)``; ``x`` is the full state (B, 5)."""
        dd = self.damage.to(x.dtype).reshape(-1, 1)
        w, z = x[:, :3], x[:, 3:5]
        return dd * (w @ self.dA.T + u @ self.dB.T + z @ self.dG.T)

    def nominal_rate_model(self) -> Tuple[Tensor, Tensor, Tensor]:
        """``(A, B, G)`` of the intact aircraft, ``(3, 3), (3, 3), (3, 2)``: what eq. (98) inverts."""
        return self.A_nom.clone(), self.B_nom.clone(), self.G_nom.clone()

    def nominal_linear_model(self):
        """Full 5-state linear model of the intact aircraft, ``(A (5, 5), B (5, 3))``."""
        kt = 1.0 if self.scale == "model" else math.sqrt(FROUDE_SCALE)
        A = torch.zeros(5, 5, dtype=torch.float64)
        A[:3, :3] = self.A_nom
        A[:3, 3:] = self.G_nom
        A[3, 1] = 1.0
        A[3, 3] = kt * Z_ALPHA[0]
        A[4, 0] = self.sin_a0
        A[4, 2] = -self.cos_a0
        A[4, 4] = kt * Y_BETA[0]
        B = torch.zeros(5, 3, dtype=torch.float64)
        B[:3] = self.B_nom
        return A, B

    def describe(self):
        return {"damage": self.damage.tolist(), "scale": self.scale, "alpha0_deg": math.degrees(self.alpha0),
                "x0": self.x0.tolist()}
