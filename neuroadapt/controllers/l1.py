"""L1 adaptive control: state predictor, fast adaptation by projection, low-pass filtered control.

Cao & Hovakimyan, "Design and analysis of a novel L1 adaptive control architecture with
guaranteed transient performance", IEEE TAC 53(2), 2008; Hovakimyan & Cao, *L1 Adaptive Control
Theory*, SIAM 2010, §2.2 (matched nonlinear uncertainty), eqs. (2.64)–(2.67).

For ``dx/dt = A x + B (u + Δ(x))``, ``Δ = Θ*ᵀφ(x)``, a baseline ``u_bl = −K_x x + K_r r`` with
``A − B K_x = A_m``, ``B K_r = B_m`` (as in MRAC) and the adaptive part ``u_L1``:

    predictor   dx̂/dt = A x̂ + B (u + K_x (x − x̂) + Θ̂ᵀφ(x)) = A_m x̂ + B (u + K_x x + Θ̂ᵀφ)   (2.64)
    adaptation  dΘ̂/dt = Γ Proj(Θ̂, −φ x̃ᵀ P B),   x̃ = x̂ − x                             (2.65)
    control     u = −K_x x + K_r r − u_ad,   u_ad = C(s) [Θ̂ᵀφ]                             (2.66)

with ``C(s)`` a strictly proper low-pass filter, ``C(0) = 1``.  The prediction error obeys
``dx̃/dt = A_m x̃ + B Θ̃ᵀφ`` whatever ``u`` is, so ``V = x̃ᵀPx̃ + tr(Θ̃ᵀΓ⁻¹Θ̃)`` has
``dV/dt = −x̃ᵀQx̃`` (projection only helps), and ``‖x̃‖_∞ ≤ √(θ_max / (λ_min(P) Γ))``: the
prediction error falls as ``Γ^{−1/2}`` while the control, behind ``C(s)``, keeps the filter's
bandwidth however large Γ is.  The predictor uses the command the plant receives (``u_cmd``, so
sampling and input delays are seen by it) and the reference ``K_r r`` bypasses the filter, so the
nominal tracking of ``x_m`` is MRAC's.

The adaptation is any :class:`~neuroadapt.laws.AdaptiveLaw`: the controller hands it
``e = x − x̂`` (the prediction error with neuroadapt's sign, ``e = −x̃``), so the ``gradient``
term is eq. (2.65) and σ/e-modification and projection compose as for MRAC.
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
import torch

from .._validate import as_tensor, positive
from ..approximators.base import Approximator
from ..errors import ConfigError
from ..laws.base import AdaptiveLaw
from ..registry import register
from ..sim.block import StateDecl
from .base import Controller
from .linear import model_matching


def filter_realization(num: Sequence[float], den: Sequence[float], field: str = "controller.C_den"):
    """Controllable canonical realization ``(A_f, b_f, c_f)`` of a strictly proper ``C(s) = num/den``.

    Coefficients highest power first; ``den`` is made monic.  Checks that ``den`` is Hurwitz, that
    ``C`` is strictly proper (``deg num < deg den``) and that ``C(0) = 1``.

    Returns
    -------
    A_f : (k, k), b_f : (k,), c_f : (k,)
        ``dz/dt = A_f z + b_f v``, ``y = c_f · z``.
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if den.size < 2:
        raise ConfigError(field, f"needs degree >= 1, got {den.tolist()}")
    if num.size >= den.size:
        raise ConfigError(field.replace("C_den", "C_num"), f"C(s) must be strictly proper: numerator {num.tolist()} "
                                                           f"vs denominator {den.tolist()}")
    num, den = num / den[0], den / den[0]
    if np.any(np.roots(den).real >= 0):
        raise ConfigError(field, f"C(s) must be stable; poles {np.roots(den).tolist()}")
    if abs(np.polyval(num, 0.0) / den[-1] - 1.0) > 1e-9:
        raise ConfigError(field.replace("C_den", "C_num"), f"C(0) must be 1 (got {np.polyval(num, 0.0) / den[-1]:.6g})")
    k = den.size - 1
    A = np.zeros((k, k))
    A[:-1, 1:] = np.eye(k - 1)
    A[-1, :] = -den[1:][::-1]
    b = np.zeros(k)
    b[-1] = 1.0
    c = np.zeros(k)
    c[: num.size] = num[::-1]
    return (torch.as_tensor(A, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64),
            torch.as_tensor(c, dtype=torch.float64))


@register("controller", "l1")
class L1Adaptive(Controller):
    """L1 adaptive state-feedback controller (see the module docstring, Hovakimyan & Cao 2010 §2.2).

    Parameters
    ----------
    network : Approximator
        Features ``φ(x)`` of the matched uncertainty.
    law : AdaptiveLaw
        Adaptation of ``Θ̂`` driven by ``e = x − x̂``; a projection (``norm_ball``) gives eq. (2.65).
    Q : (n, n), optional
        Lyapunov weight of the predictor error (identity).
    K_x : (p, n), K_r : (p, q), optional
        Baseline gains (model matching from the plant's nominal model when omitted).
    bandwidth : float
        ``ω_c`` of the default filter ``C(s) = ω_c / (s + ω_c)``, rad/s.
    C_num, C_den : sequence of float, optional
        Any strictly proper, stable ``C(s)`` with ``C(0) = 1`` (coefficients highest power first),
        one filter per input channel; replaces ``bandwidth``.
    Theta0 : (m, p), optional
        Initial weights (zeros).

    States: ``Theta`` (m, p), ``x_pred`` (n) — the predictor ``x̂``, starting at the plant's ``x0`` —
    and ``u_f`` (p, k), the filter states.
    Signals written: ``u``, ``e`` (``x − x_m``), ``u_ad`` (``C(s)[Θ̂ᵀφ]``), ``eta`` (``Θ̂ᵀφ``), ``phi``,
    ``x_tilde`` (``x̂ − x``).
    """

    def __init__(self, network: Approximator, law: AdaptiveLaw, Q=None, K_x=None, K_r=None,
                 bandwidth: float = 20.0, C_num: Optional[Sequence[float]] = None,
                 C_den: Optional[Sequence[float]] = None, Theta0=None):
        super().__init__()
        if not isinstance(network, Approximator):
            raise ConfigError("network", f"expected an Approximator (features(x)), got {type(network).__name__}")
        if not isinstance(law, AdaptiveLaw):
            raise ConfigError("law", f"expected an AdaptiveLaw, got {type(law).__name__}")
        self.network = network
        self.law = law
        self._Q = None if Q is None else as_tensor(Q, "controller.Q", ndim=2)
        self._K_x = None if K_x is None else as_tensor(K_x, "controller.K_x")
        self._K_r = None if K_r is None else as_tensor(K_r, "controller.K_r")
        self._Theta0 = None if Theta0 is None else as_tensor(Theta0, "controller.Theta0")
        if (C_num is None) != (C_den is None):
            raise ConfigError("controller.C_num", "give both C_num and C_den, or neither (then C = ω_c/(s + ω_c))")
        if C_num is None:
            w = positive(bandwidth, "controller.bandwidth")
            C_num, C_den = [w], [1.0, w]
        self.bandwidth = float(bandwidth)
        A_f, b_f, c_f = filter_realization(C_num, C_den)
        self.register_buffer("A_f", A_f)
        self.register_buffer("b_f", b_f)
        self.register_buffer("c_f", c_f)

    @property
    def has_exact_update(self) -> bool:
        return self.law.has_stiff or self.law.projection is not None

    def bind(self, loop):
        plant = loop.plant
        mm = model_matching(loop, "l1", self._K_x, self._K_r, self._Q)
        n, p = mm.B.shape
        if self.network.n_inputs != n:
            raise ConfigError("network", f"network input size {self.network.n_inputs} != plant state size {n}")
        for name in ("K_x", "K_r", "P", "B", "Q"):
            self.register_buffer(name, getattr(mm, name))
        self.register_buffer("A_c", mm.A_m)
        self.register_buffer("x0", plant.x0.clone())
        self.n, self.n_out = n, p
        m = self.network.n_features
        self.law.bind(mm.law_constants, {"e", "x", "x_m", "r"}, m, p, owner="L1Adaptive")
        th0 = torch.zeros(m, p, dtype=torch.float64) if self._Theta0 is None else self._Theta0
        if tuple(th0.shape[-2:]) != (m, p):
            raise ConfigError("controller.Theta0", f"expected shape {(m, p)}, got {tuple(th0.shape)}")
        self.register_buffer("Theta0", th0)

    def state_decl(self):
        k = self.A_f.shape[0]
        return {"Theta": StateDecl(tuple(self.Theta0.shape[-2:])), "x_pred": StateDecl((self.n,)),
                "u_f": StateDecl((self.n_out, k))}

    def initial_state(self, batch, dtype, device):
        k = self.A_f.shape[0]
        return {"Theta": self.Theta0.to(dtype=dtype, device=device), "x_pred": self.x0.to(dtype=dtype, device=device),
                "u_f": torch.zeros(self.n_out, k, dtype=dtype, device=device)}

    def output(self, t, s, sig):
        x = self.measurement(sig)
        phi = self.network.features(x)
        eta = torch.einsum("bm,bmp->bp", phi, s["Theta"])
        u_ad = s["u_f"] @ self.c_f  # (B, p)
        u = -x @ self.K_x.T + sig["r"] @ self.K_r.T - u_ad
        return {"u": u, "e": x - sig["x_m"], "u_ad": u_ad, "eta": eta, "phi": phi, "x_tilde": s["x_pred"] - x}

    def _signals(self, sig):
        x = self.measurement(sig)
        return {"e": -sig["x_tilde"], "x": x, "x_m": sig["x_m"], "r": sig["r"]}

    def derivative(self, t, s, sig):
        x = self.measurement(sig)
        xp = s["x_pred"]
        drive = sig["u_cmd"] + x @ self.K_x.T + sig["eta"]
        return {"Theta": self.law.rate(s["Theta"], sig["phi"], self._signals(sig)),
                "x_pred": xp @ self.A_c.T + drive @ self.B.T,
                "u_f": s["u_f"] @ self.A_f.T + sig["eta"].unsqueeze(2) * self.b_f}

    def exact_update(self, t, dt, s, sig):
        Theta = s["Theta"]
        if self.law.has_stiff:
            return {"Theta": self.law.exact_update(Theta, sig["phi"], self._signals(sig), dt)}
        return {"Theta": self.law.post_step(Theta)}
