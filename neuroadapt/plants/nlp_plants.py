"""Plants of the NLP (nonlinearly parametrized) class of Annaswamy et al. (2001).

``papers/annaswamy_nlp_minmax.md``: the generic class (9.1), the Stribeck mass with a per-member
friction sign (§4.1), the stirred tank reactor (9.80, §4.2), the magnetic bearing (9.82–9.83,
§4.3) and the second-order plant ``W(s, p)`` of the adaptive-observer example (9.56, §3).
The chapter gives no numbers for the reactor, the bearing or the observer plant; the defaults
here are declared choices (see ``papers_repro/annaswamy2001/REPORT.md``).
"""
from __future__ import annotations

from typing import Callable, Optional, Sequence

import torch

from .._validate import as_tensor, positive
from ..errors import ConfigError
from ..registry import register
from .base import Plant
from .library import StribeckMass

Tensor = torch.Tensor

__all__ = ["StribeckMassSigned", "NLPPlant", "StirredTankReactor", "MagneticBearing", "SecondOrderNLPPlant"]


@register("plant", "stribeck_mass_signed")
class StribeckMassSigned(StribeckMass):
    """:class:`StribeckMass` with the friction sign ``s_F`` per batch member (``(B,)`` of ±1).

    ``x1' = x2``, ``x2' = u + s_F F(x2)`` — so the physical (``s_F = −1``) and the printed
    (``s_F = +1``, eq. 9.67) signs run as one batch.
    """

    def __init__(self, s_F=(-1,), **kw):
        super().__init__(s_F=-1, **kw)
        sF = torch.as_tensor(s_F, dtype=torch.float64).reshape(-1)
        if not bool(((sF == 1) | (sF == -1)).all()):
            raise ConfigError("plant.s_F", f"entries must be +1 or -1, got {s_F!r}")
        self.register_buffer("s_F_vec", sF)

    def f(self, t, x, u):
        v = x[:, 1]
        return torch.stack([v, u[:, 0] + self.s_F_vec * self.friction(v)], dim=1)


@register("plant", "nlp")
class NLPPlant(Plant):
    """Generic plant of the class (9.1)::

        dX_p/dt = A_p(p) X_p + b_p [u + Σ_i f_i(φ_i(X_p), θ_i) + φ(X_p)ᵀψ]

    Parameters
    ----------
    A_p : callable or (n, n)
        ``A_p(p) -> (n, n)`` (A5) or a constant matrix.
    b_p : (n,)
    p : float
        True value of the scalar p.
    f_terms : sequence of (f, phi, theta)
        True nonlinear terms: ``f(phi(x), theta)`` with the true ``theta``.
    varphi : callable, optional, psi : (l,)
        Linear part.
    x0 : (n,) or (B, n)
    """

    def __init__(self, A_p, b_p, p: float = 0.0, f_terms: Sequence = (), varphi: Optional[Callable] = None,
                 psi=None, x0=None):
        b = as_tensor(b_p, "plant.b_p").reshape(-1)
        self.n_states = b.shape[0]
        super().__init__(x0)
        self.register_buffer("b_p", b)
        self.p = float(p)
        A = A_p(self.p) if callable(A_p) else A_p
        A = as_tensor(A, "plant.A_p", ndim=2)
        if A.shape != (self.n_states, self.n_states):
            raise ConfigError("plant.A_p", f"expected ({self.n_states}, {self.n_states}), got {tuple(A.shape)}")
        self.register_buffer("A", A)
        self.f_terms = list(f_terms)
        self.varphi = varphi
        self.register_buffer("psi", torch.zeros(0, dtype=torch.float64) if psi is None
                             else as_tensor(psi, "plant.psi").reshape(-1))

    def disturbance(self, x: Tensor) -> Tensor:
        """``Σ f_i(φ_i, θ_i) + φᵀψ``, ``(B,)``."""
        d = torch.zeros(x.shape[0], dtype=x.dtype)
        for f, phi, th in self.f_terms:
            d = d + f(phi(x), torch.full((x.shape[0],), float(th), dtype=x.dtype))
        if self.varphi is not None:
            d = d + (self.varphi(x) * self.psi).sum(-1)
        return d

    def f(self, t, x, u):
        return x @ self.A.T + (u[:, 0] + self.disturbance(x)).unsqueeze(1) * self.b_p

    def nominal_linear_model(self):
        return self.A.clone(), self.b_p.reshape(-1, 1).clone()


@register("plant", "stirred_tank_reactor")
class StirredTankReactor(Plant):
    """Continuous stirred tank reactor, eq. (9.80) (sheet §4.2); states ``[X1, X2, T*]``.

    ::

        X1' = −κ0 e^{−κ1/(T* + T_amb)} X1 + d (X1in − X1)
        X2' =  κ0 e^{−κ1/(T* + T_amb)} X1 − d X2
        T*' = −(q/ρ) T* + (1/ρ)(h κ0 e^{−κ1/(T* + T_amb)} X1 + u)

    ``T* = T − T_amb`` (K), concentrations in mol/L, u the heat input.  The chapter gives no
    numbers; the defaults are declared, dimensionally consistent choices (a mildly exothermic
    first-order reaction): κ0 = 2·10⁴ 1/s-scale, κ1 = 4000 K, T_amb = 300 K, d = 0.5, X1in = 1,
    h = 20, q = 1, ρ = 1.
    """

    n_states = 3
    n_inputs = 1

    def __init__(self, kappa0: float = 2.0e4, kappa1: float = 4000.0, T_amb: float = 300.0, d: float = 0.5,
                 X1in: float = 1.0, h: float = 20.0, q: float = 1.0, rho: float = 1.0, x0=(1.0, 0.0, 0.0)):
        super().__init__(x0)
        self.kappa0 = positive(kappa0, "plant.kappa0")
        self.kappa1 = positive(kappa1, "plant.kappa1")
        self.T_amb = positive(T_amb, "plant.T_amb")
        self.d = positive(d, "plant.d")
        self.X1in = positive(X1in, "plant.X1in")
        self.h_r = positive(h, "plant.h")
        self.q = positive(q, "plant.q")
        self.rho = positive(rho, "plant.rho")

    def rate(self, x: Tensor) -> Tensor:
        """Reaction rate ``κ0 e^{−κ1/(T* + T_amb)} X1``."""
        return self.kappa0 * torch.exp(-self.kappa1 / (x[:, 2] + self.T_amb)) * x[:, 0]

    def f(self, t, x, u):
        rr = self.rate(x)
        return torch.stack([-rr + self.d * (self.X1in - x[:, 0]), rr - self.d * x[:, 1],
                            (-self.q * x[:, 2] + self.h_r * rr + u[:, 0]) / self.rho], 1)

    def describe(self):
        return {k: getattr(self, k) for k in ("kappa0", "kappa1", "T_amb", "d", "X1in", "h_r", "q", "rho")}


@register("plant", "magnetic_bearing")
class MagneticBearing(Plant):
    """Magnetic bearing rotor, eq. (9.82) (sheet §4.3); states ``[z, ż]`` (m, m/s).

    ``M z̈ − M g = n²μ0A (i0 + u/2)² / (4 (h0 − z)²) − n²μ0A (i0 − u/2)² / (4 (h0 + z)²)``, ``|u| < 2 i0``
    (the input is clipped there).  Written as (9.83): ``z̈ − g = f1 + f2 u + f3 u²`` with
    ``α = n²μ0A/(4M)``.  Gravity acts along +z as printed.  The chapter gives no numbers;
    defaults are declared laboratory-scale values: n = 200 turns, A = 4 cm², μ0 = 4π·10⁻⁷,
    M = 1 kg, i0 = 1 A, h0 = 1 mm (nominal gap), g = 9.81.
    """

    n_states = 2
    n_inputs = 1

    def __init__(self, n_turns: float = 200.0, mu0: float = 4e-7 * 3.141592653589793, A: float = 4e-4,
                 M: float = 1.0, i0: float = 1.0, h0: float = 1e-3, g: float = 9.81, x0=(0.0, 0.0)):
        super().__init__(x0)
        self.alpha = positive(n_turns, "plant.n_turns") ** 2 * positive(mu0, "plant.mu0") * positive(A, "plant.A") \
            / (4 * positive(M, "plant.M"))
        self.i0 = positive(i0, "plant.i0")
        self.h0 = positive(h0, "plant.h0")
        self.g = float(g)

    def forces(self, z: Tensor, u: Tensor, h0=None, alpha=None):
        """``(f1, f2, f3)`` of (9.83) at gap ``h0`` (true by default)."""
        h0 = self.h0 if h0 is None else h0
        al = self.alpha if alpha is None else alpha
        den = (h0 - z) ** 2 * (h0 + z) ** 2
        f1 = 4 * al * h0 * z * self.i0 ** 2 / den
        f2 = 2 * al * (h0 ** 2 + z ** 2) * self.i0 / den
        f3 = al * h0 * z / den
        return f1, f2, f3

    def f(self, t, x, u):
        z = x[:, 0]
        uu = u[:, 0].clamp(-2 * self.i0 * 0.999, 2 * self.i0 * 0.999)
        f1, f2, f3 = self.forces(z, uu)
        return torch.stack([x[:, 1], self.g + f1 + f2 * uu + f3 * uu * uu], 1)


@register("plant", "second_order_nlp")
class SecondOrderNLPPlant(Plant):
    """``y = W(s, p) u`` with ``W = (b1(p) s + b2(p)) / (s² + a1(p) s + a2(p))`` (9.56, n = 2),
    in controllable canonical form; output ``y = b2 x1 + b1 x2``.

    Parameters
    ----------
    coeffs : callable
        ``coeffs(p) -> (a1, a2, b1, b2)`` floats; the plant must be stable for every p (A2-2).
    p : float
        True parameter.
    """

    n_states = 2
    n_inputs = 1
    n_outputs = 1

    def __init__(self, coeffs: Callable, p: float, x0=(0.0, 0.0)):
        super().__init__(x0)
        self.coeffs = coeffs
        self.p = float(p)
        a1, a2, b1, b2 = (float(c) for c in coeffs(torch.tensor(self.p, dtype=torch.float64)))
        if not (a1 > 0 and a2 > 0):
            raise ConfigError("plant.coeffs", f"W(s, p={p}) is not stable: a1={a1}, a2={a2}")
        self.a1, self.a2, self.b1, self.b2 = a1, a2, b1, b2

    def f(self, t, x, u):
        return torch.stack([x[:, 1], -self.a2 * x[:, 0] - self.a1 * x[:, 1] + u[:, 0]], 1)

    def h(self, t, x):
        return (self.b2 * x[:, 0] + self.b1 * x[:, 1]).unsqueeze(1)
