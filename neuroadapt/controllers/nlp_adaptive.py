"""Min–max adaptive control of nonlinearly parametrized (NLP) systems.

Annaswamy et al. (2001), ch. 9 of *Adaptive Control Systems*; ``papers/annaswamy_nlp_minmax.md``.

* :class:`NLPAdaptiveController` — the general controller of sheet §2 (eqs. 9.43–9.52) for
  any plant of the class (9.1)
  ``dX_p/dt = A_p(p) X_p + b_p [u + Σ_i f_i(φ_i, θ_i) + φᵀψ]`` with reference model
  ``dX_m/dt = A_m X_m + b_m r``, ``b_m = α b_p``, ``A_p(p) + b_m g(p)ᵀ = A_m``.
* :class:`StribeckNLPController` — the friction compensator of sheet §4.1 (eqs. 9.71–9.74,
  both friction signs ``s_F``), with the comparison laws of Sims 2 and 3 and a plain gradient
  law on the same nonlinear model as modes.

Conventions: ``E = X_p − X_m``; ``e_c = hᵀE`` (or ``D(s)[∫e]`` for the friction loop);
``e_ε = e_c − ε sat(e_c/ε)`` (9.44); every nonlinear estimate has a free copy ``θ̄`` with a
pull-back ``−γ₁(θ̄ − θ̂)`` and the controller reads ``θ̂ = Π_Θ(θ̄)`` (9.47–9.48).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence

import numpy as np
import torch

from .._validate import as_tensor, nonneg, positive
from ..errors import BuildError, ConfigError
from ..laws.minmax import dead_zone_error, lemma31, minmax_scalar, sat
from ..registry import register
from ..sim.block import StateDecl
from .base import Controller

Tensor = torch.Tensor

__all__ = ["NLPTerm", "NLPAdaptiveController", "StribeckNLPController", "composite_error_gain",
           "friction_tuning"]


def _sign(x: Tensor) -> Tensor:
    return torch.sign(x)


def composite_error_gain(A_m, b_m, k: float) -> Tensor:
    """The vector ``h`` of Lemma 4.2 with ``hᵀ(sI − A_m)⁻¹ b_m = 1/(s + k)`` (sheet §1.4).

    Requires (A8): ``det(sI − A_m) = R_m(s)(s + k)``; the numerator of ``hᵀ(sI−A_m)⁻¹b_m``,
    ``Σ_j s^{n−1−j} hᵀ(Σ_{i≤j} d_i A_m^{j−i}) b_m`` (``d_i`` the characteristic coefficients),
    is matched to ``R_m(s)``.  Raises :class:`BuildError` when ``−k`` is not an eigenvalue.

    Parameters
    ----------
    A_m : (n, n), b_m : (n,) or (n, 1), k : float > 0

    Returns
    -------
    h : (n,)
    """
    A = np.asarray(torch.as_tensor(A_m, dtype=torch.float64))
    b = np.asarray(torch.as_tensor(b_m, dtype=torch.float64)).reshape(-1)
    n = A.shape[0]
    d = np.poly(A)                                   # [1, d1, ..., dn]
    R, rem = np.polydiv(d, [1.0, float(k)])
    if np.max(np.abs(rem)) > 1e-8 * max(1.0, np.max(np.abs(d))):
        raise BuildError(f"NLP controller: −k = {-k} is not an eigenvalue of A_m (assumption A8): "
                         f"det(sI − A_m) = {np.round(d, 6).tolist()}")
    M = np.zeros((n, n))
    for j in range(n):
        acc = sum(d[i] * np.linalg.matrix_power(A, j - i) @ b for i in range(j + 1))
        M[j] = acc
    h = np.linalg.solve(M, R.reshape(-1))
    return torch.as_tensor(h, dtype=torch.float64)


@dataclass
class NLPTerm:
    """One nonlinearly parametrized term ``f_i(φ_i(X_p), θ_i)`` of the plant class (9.1).

    Parameters
    ----------
    f : callable
        ``f(phi, theta)`` in torch; ``theta`` is ``(B,)`` (or ``(B, N)`` for the ``"auto"`` grid,
        then ``phi`` must broadcast as ``phi[:, None]``-style inside ``f``).
    phi : callable
        ``phi(x (B, n)) -> (B, ...)``; the known, bounded argument φ_i (A3).
    bounds : (float, float)
        ``Θ_i = [θ_min, θ_max]`` (A2).
    gamma : float
        ``γ_θi > 0`` of (9.47).
    theta0 : float
        Initial estimate, inside Θ_i.
    curvature : {"convex", "concave", "auto"} or callable
        Curvature of ``f`` in θ (declared), ``"auto"`` (detected on a grid each evaluation,
        concave cover where neither), or ``curvature(phi) -> (B,)`` ±1 per member.
    df : callable, optional
        ``∂f/∂θ(phi, theta)``; autograd when omitted.
    """

    f: Callable
    phi: Callable
    bounds: Sequence[float]
    gamma: float
    theta0: float
    curvature: object = "auto"
    df: Optional[Callable] = None
    n_grid: int = 201

    def __post_init__(self):
        lo, hi = (float(v) for v in self.bounds)
        if not lo < hi:
            raise ConfigError("term.bounds", f"need θ_min < θ_max, got {self.bounds!r}")
        if not lo <= float(self.theta0) <= hi:
            raise ConfigError("term.theta0", f"must lie in {self.bounds!r}, got {self.theta0!r}")
        positive(self.gamma, "term.gamma")
        self.bounds = (lo, hi)

    def tuning(self, x: Tensor, theta_hat: Tensor, sigma: Tensor):
        """``(f̂, a_i, ω_i)`` of (9.51) for the current state."""
        ph = self.phi(x)
        curv = self.curvature(ph) if callable(self.curvature) else self.curvature
        a, w = minmax_scalar(self.f, ph, theta_hat, self.bounds[0], self.bounds[1], sigma, curvature=curv,
                             df=self.df, n_grid=self.n_grid)
        return self.f(ph, theta_hat), a, w


@register("controller", "nlp_adaptive")
class NLPAdaptiveController(Controller):
    """NLP adaptive controller, sheet §2 (Annaswamy et al. 2001, eqs. 9.43–9.52).

    Control (9.43), (9.50)::

        u = α̂ (g(p̂)ᵀX_p + r) − Σ_i f_i(φ_i, θ̂_i) − φᵀψ̂ + u_a,
        u_a = −sign(α) sat(e_c/ε) Σ_{i=1}^{m+1} a_i*

    Laws (9.45)–(9.48), with ``Ĝ = g(p̂)ᵀX_p + r`` (9.49)::

        dψ̂/dt = sign(α) Γ e_ε φ
        dα̂/dt = −sign(α) γ_α e_ε Ĝ
        dθ̄_i/dt = sign(α) γ_θi e_ε ω_i* − γ₁(θ̄_i − θ̂_i),   θ̂_i = Π_Θi(θ̄_i)
        dp̄/dt = −γ_p e_ε ω*_{m+1} − γ₂(p̄ − p̂),            p̂ = Π_P(p̄)

    Tuning functions (9.51)–(9.52): ``(a_i*, ω_i*)`` from the min–max of
    ``sign(α e_ε)[f_i(θ_i) − f_i(θ̂_i) + ω(θ̂_i − θ_i)]`` (:mod:`neuroadapt.laws.minmax`) and
    ``a*_{m+1} = |α|_max min_ω max_p sign(e_ε)[Ĝ − G(p) − ω(p̂ − p)]``, solved as the θ-type
    problem for ``f_p(p) = −G(X_p, p)`` with ``ω*_{m+1} = −ω′``.  Inside the dead zone the sign
    is taken as ``sign(e_c)`` (sheet §2.3), which keeps ``u_a`` continuous.

    Parameters
    ----------
    b_p : (n,)
        Input vector of the plant (9.1).
    g : callable
        ``g(p (B,)) -> (B, n)`` with ``A_p(p) + b_m g(p)ᵀ = A_m`` (A7).
    p_bounds : (float, float), p0 : float, gamma_p : float
        ``P`` (A2), initial estimate and gain of (9.48).  ``p_bounds=None`` means no unknown p
        (then ``g`` is called with the nominal ``p0``).
    p_curvature : {"convex", "concave", "auto"} or callable
        Curvature in p of ``G(X_p, p) = g(p)ᵀX_p + r``.
    terms : list of NLPTerm
        The nonlinear terms f_i.
    varphi : callable, optional
        ``varphi(x) -> (B, l)``, regressor of the linear part ψ; ``Gamma`` ``(l, l)`` or scalar, ``psi0``.
    sign_alpha : ±1, alpha_max : float ≥ |α|, alpha0 : float, gamma_alpha : float
        (A6) and the law (9.46).
    k : float
        Pole of the scalar error model, ``−k`` an eigenvalue of ``A_m`` (A8).
    eps : float
        Dead-zone width ε > 0 (9.44).
    gamma1, gamma2 : float
        Pull-back gains of the projections (9.47)–(9.48).

    Signals written: ``u``, ``e`` (= X_p − X_m), ``e_c``, ``e_eps``, ``u_a``, ``a_sum``.
    States: ``psi`` (l), ``alpha`` (1), ``theta_bar`` (m), ``p_bar`` (1).
    """

    def __init__(self, b_p, g: Callable, terms: Sequence[NLPTerm] = (), varphi: Optional[Callable] = None,
                 Gamma=1.0, psi0=None, sign_alpha: int = 1, alpha_max: float = 1.0, alpha0: float = 1.0,
                 gamma_alpha: float = 1.0, p_bounds=None, p0: float = 0.0, gamma_p: float = 1.0,
                 p_curvature="auto", dg: Optional[Callable] = None, k: float = 1.0, eps: float = 1e-3,
                 gamma1: float = 1.0, gamma2: float = 1.0, n_grid: int = 201):
        super().__init__()
        self.register_buffer("b_p", as_tensor(b_p, "controller.b_p").reshape(-1))
        if not callable(g):
            raise ConfigError("controller.g", f"must be a callable g(p) -> (B, n), got {g!r}")
        self.g = g
        self.dg = dg
        self.terms: List[NLPTerm] = list(terms)
        for i, t in enumerate(self.terms):
            if not isinstance(t, NLPTerm):
                raise ConfigError(f"controller.terms[{i}]", f"expected an NLPTerm, got {type(t).__name__}")
        self.varphi = varphi
        if sign_alpha not in (-1, 1):
            raise ConfigError("controller.sign_alpha", f"must be +1 or -1, got {sign_alpha!r}")
        self.sign_alpha = int(sign_alpha)
        self.alpha_max = positive(alpha_max, "controller.alpha_max")
        self.alpha0 = float(alpha0)
        self.gamma_alpha = nonneg(gamma_alpha, "controller.gamma_alpha")
        self.k = positive(k, "controller.k")
        self.eps = positive(eps, "controller.eps")
        self.gamma1 = nonneg(gamma1, "controller.gamma1")
        self.gamma2 = nonneg(gamma2, "controller.gamma2")
        self.n_grid = int(n_grid)
        if p_bounds is not None:
            lo, hi = (float(v) for v in p_bounds)
            if not lo < hi or not lo <= float(p0) <= hi:
                raise ConfigError("controller.p_bounds", f"need p_min < p_max and p0 inside, got {p_bounds!r}, p0={p0!r}")
            self.p_bounds = (lo, hi)
        else:
            self.p_bounds = None
        self.p0 = float(p0)
        self.gamma_p = nonneg(gamma_p, "controller.gamma_p")
        self.p_curvature = p_curvature
        self._Gamma = as_tensor(Gamma, "controller.Gamma")
        self._psi0 = psi0

    # ------------------------------------------------------------------ build
    def bind(self, loop):
        ref = loop.ref_model
        if ref is None or not hasattr(ref, "A_m"):
            raise BuildError("controller (NLP adaptive) needs a linear reference model with A_m, b_m")
        n = self.b_p.shape[0]
        if ref.A_m.shape[0] != n:
            raise BuildError(f"ref_model.A_m is {tuple(ref.A_m.shape)} but b_p has {n} entries")
        self.register_buffer("A_m", ref.A_m.clone())
        self.register_buffer("b_m", ref.B_m.reshape(-1).clone())
        self.register_buffer("h", composite_error_gain(self.A_m, self.b_m, self.k))
        l = 0
        if self.varphi is not None:
            l = int(self.varphi(torch.zeros(1, n, dtype=torch.float64)).shape[-1])
        self.l = l
        G = self._Gamma
        self.register_buffer("Gamma", G * torch.eye(l, dtype=torch.float64) if G.ndim == 0 else G.reshape(l, l))
        psi0 = torch.zeros(l, dtype=torch.float64) if self._psi0 is None else as_tensor(self._psi0, "controller.psi0")
        self.register_buffer("psi0", psi0.reshape(-1) if psi0.ndim <= 1 else psi0)

    def state_decl(self):
        return {"psi": StateDecl((self.l,)), "alpha": StateDecl((1,)), "theta_bar": StateDecl((len(self.terms),)),
                "p_bar": StateDecl((1,))}

    def initial_state(self, batch, dtype, device):
        th0 = torch.tensor([t.theta0 for t in self.terms], dtype=dtype)
        return {"psi": self.psi0.to(dtype), "alpha": torch.tensor([self.alpha0], dtype=dtype), "theta_bar": th0,
                "p_bar": torch.tensor([self.p0], dtype=dtype)}

    # ------------------------------------------------------------------ pieces
    def theta_hat(self, theta_bar: Tensor) -> Tensor:
        """Projection Π_Θ of (9.47), per term: ``(B, m)``."""
        if not self.terms:
            return theta_bar
        lo = torch.tensor([t.bounds[0] for t in self.terms], dtype=theta_bar.dtype)
        hi = torch.tensor([t.bounds[1] for t in self.terms], dtype=theta_bar.dtype)
        return torch.maximum(torch.minimum(theta_bar, hi), lo)

    def p_hat(self, p_bar: Tensor) -> Tensor:
        """Projection Π_P of (9.48): ``(B,)``."""
        p = p_bar[:, 0]
        if self.p_bounds is None:
            return torch.full_like(p, self.p0)
        return p.clamp(self.p_bounds[0], self.p_bounds[1])

    def _G(self, x: Tensor, r: Tensor, p: Tensor) -> Tensor:
        """``G(X_p, p) = g(p)ᵀX_p + r`` (9.49); ``p`` ``(B,)`` or ``(B, N)``."""
        r0 = r[:, 0]
        if p.ndim == 1:
            return (self.g(p) * x).sum(-1) + r0
        B, N = p.shape
        gv = self.g(p.reshape(-1)).reshape(B, N, -1)
        return (gv * x.unsqueeze(1)).sum(-1) + r0.unsqueeze(1)

    def tuning(self, x: Tensor, r: Tensor, e_c: Tensor, s: dict):
        """All tuning functions: ``a`` ``(B, m+1)`` and ``omega`` ``(B, m+1)`` (the last is ω*_{m+1})."""
        B = x.shape[0]
        sig_th = self.sign_alpha * _sign(e_c)          # sign(α e_ε), sign(e_c) inside the band
        th = self.theta_hat(s["theta_bar"])
        a_list, w_list = [], []
        for i, term in enumerate(self.terms):
            _, a, w = term.tuning(x, th[:, i], sig_th)
            a_list.append(a)
            w_list.append(w)
        if self.p_bounds is not None:
            sig_p = _sign(e_c)
            ph = self.p_hat(s["p_bar"])

            def fp(_, p):
                return -self._G(x, r, p)

            dfp = None
            if self.dg is not None:
                def dfp(_, p):
                    return -(self.dg(p) * x).sum(-1)
            # the declared curvature is that of G in p; f_p = −G has the opposite one
            pc = self.p_curvature(x) if callable(self.p_curvature) else self.p_curvature
            if isinstance(pc, str):
                pc = {"convex": "concave", "concave": "convex"}.get(pc, pc)
            else:
                pc = -torch.as_tensor(pc, dtype=x.dtype)
            a, w = minmax_scalar(fp, None, ph, self.p_bounds[0], self.p_bounds[1], sig_p, curvature=pc,
                                 df=dfp, n_grid=self.n_grid)
            a_list.append(self.alpha_max * a)
            w_list.append(-w)
        else:
            a_list.append(torch.zeros(B, dtype=x.dtype))
            w_list.append(torch.zeros(B, dtype=x.dtype))
        return torch.stack(a_list, 1), torch.stack(w_list, 1)

    # ------------------------------------------------------------------ block
    def output(self, t, s, sig):
        x = self.measurement(sig)
        x_m = sig["x_m"]
        r = sig["r"]
        E = x - x_m
        e_c = E @ self.h
        e_eps = dead_zone_error(e_c, self.eps)
        th = self.theta_hat(s["theta_bar"])
        ph = self.p_hat(s["p_bar"])
        G_hat = self._G(x, r, ph)
        f_hat = torch.zeros_like(e_c)
        for i, term in enumerate(self.terms):
            f_hat = f_hat + term.f(term.phi(x), th[:, i])
        lin = (self.varphi(x) * s["psi"]).sum(-1) if self.l else torch.zeros_like(e_c)
        a, w = self.tuning(x, r, e_c, s)
        u_a = -self.sign_alpha * sat(e_c / self.eps) * a.sum(1)
        u = s["alpha"][:, 0] * G_hat - f_hat - lin + u_a
        return {"u": u.unsqueeze(1), "e": E, "e_c": e_c.unsqueeze(1), "e_eps": e_eps.unsqueeze(1),
                "u_a": u_a.unsqueeze(1), "a_sum": a.sum(1, keepdim=True), "nlp_omega": w, "nlp_G_hat": G_hat}

    def derivative(self, t, s, sig):
        x = self.measurement(sig)
        e_eps = sig["e_eps"][:, 0]
        w = sig["nlp_omega"]
        sa = float(self.sign_alpha)
        out = {}
        if self.l:
            out["psi"] = sa * e_eps.unsqueeze(1) * (self.varphi(x) @ self.Gamma.T)
        else:
            out["psi"] = torch.zeros_like(s["psi"])
        out["alpha"] = (-sa * self.gamma_alpha * e_eps * sig["nlp_G_hat"]).unsqueeze(1)
        m = len(self.terms)
        if m:
            gam = torch.tensor([t.gamma for t in self.terms], dtype=x.dtype)
            tb = s["theta_bar"]
            out["theta_bar"] = sa * gam * e_eps.unsqueeze(1) * w[:, :m] - self.gamma1 * (tb - self.theta_hat(tb))
        else:
            out["theta_bar"] = torch.zeros_like(s["theta_bar"])
        if self.p_bounds is not None:
            pb = s["p_bar"][:, 0]
            out["p_bar"] = (-self.gamma_p * e_eps * w[:, m] - self.gamma2 * (pb - self.p_hat(s["p_bar"]))).unsqueeze(1)
        else:
            out["p_bar"] = torch.zeros_like(s["p_bar"])
        return out


# ====================================================================== friction (sheet §4.1)

def stribeck_f(v: Tensor, theta: Tensor) -> Tensor:
    """``f(ẋ, θ) = sgn(ẋ) exp(−θ ẋ²)`` (9.68)."""
    return torch.sign(v) * torch.exp(-theta * v * v)


def friction_tuning(v: Tensor, theta_hat: Tensor, sigma: Tensor, theta_min: float, theta_max: float):
    """Lemma 3.1 for the Stribeck term (sheet §4.1.3): convex case iff ``σ sgn(ẋ) = +1``.

    Returns ``(a0, omega0)`` ``(B,)``; ``a0 = 0``, ``ω0 = −sgn(v) v² e^{−θ̂v²}`` in the concave case
    or at ``v = 0``.
    """
    sg = torch.sign(v)
    v2 = v * v
    f_min = sg * torch.exp(-theta_min * v2)
    f_max = sg * torch.exp(-theta_max * v2)
    f_hat = sg * torch.exp(-theta_hat * v2)
    df_hat = -sg * v2 * torch.exp(-theta_hat * v2)
    convex = (sigma * sg) > 0
    return lemma31(f_min, f_max, f_hat, df_hat, theta_hat, theta_min, theta_max, sigma, convex)


MODES = ("minmax", "gradient", "linear", "sqrt")


@register("controller", "stribeck_nlp")
class StribeckNLPController(Controller):
    """Friction compensation with the Stribeck model, sheet §4.1.3 (eqs. 9.71–9.74, sign switch s_F).

    Plant ``ẍ = u + s_F F(ẋ)``; reference ``(s² + 2ζω_n s + ω_n²)[x_m] = ω_n² r`` (9.70);
    ``e = x − x_m``, ``e_c = ė + 2ζω_n e + ω_n² ∫e`` (sheet §4.1.3, reconstructed)::

        u = −k e_c − (2ζω_n ẋ + ω_n² x) + ω_n² r − s_F F̂ − a₀ sat(e_c/ε)          (9.71)
        F̂ = φᵀψ̂ + β̂ f(ẋ, θ̂),   φ = [sgn ẋ, ẋ],   f = sgn(ẋ) e^{−θẋ²}              (9.68)
        dψ̂/dt = s_F Γ_ψ e_ε φ                                                       (9.72)
        dθ̄/dt = s_F γ_θ e_ε ω₀ − γ₁(θ̄ − θ̂),  θ̂ = Π_Θ(θ̄)                          (9.73)
        dβ̂/dt = s_F γ_β e_ε f(ẋ, θ̂)                                                (9.74)

    with ``(a₀, ω₀)`` from Lemma 3.1 at ``σ = sign(s_F e_c)``, ``a₀`` scaled by ``beta_max``.

    Modes
    -----
    ``"minmax"`` (Sim 1); ``"gradient"``: the same model and dead zone with ``a₀ ≡ 0`` and
    ``ω₀ = ∂f/∂θ(θ̂)`` (certainty-equivalence baseline); ``"linear"`` (Sim 2, 9.77–9.78): ``F̂ =
    φᵀψ̂``, ``dψ̂/dt = s_F Γ e_c φ``, no dead zone; ``"sqrt"`` (Sim 3, 9.79): regressor
    ``[sgn ẋ, |ẋ|^{1/2} sgn ẋ, ẋ]``.

    Parameters
    ----------
    s_F : ±1 or (B,) tensor
        Friction sign the controller assumes (−1 physical, +1 printed); per member allowed.
    omega_n, zeta : float
        Reference model (must match the reference-model block).
    k, eps : float
        Error pole and dead-zone width.
    Gamma_psi : (l,) diagonal gains; gamma_theta, gamma_beta, gamma1 : float
    theta_bounds : (float, float)
        Θ for θ = 1/v_s².
    beta_max : float
        Known bound multiplying Lemma 3.1's a₀ (sheet §6; 1 N = "unscaled").
    psi0, theta0, beta0 : initial estimates.

    States: ``int_e`` (1), ``psi`` (l), ``theta_bar`` (1), ``beta`` (1).
    Signals: ``u``, ``e``, ``e_c``, ``e_eps``, ``a0``, ``omega0``, ``F_hat``, ``theta_hat``.
    """

    def __init__(self, mode: str = "minmax", s_F=-1, omega_n: float = 5.0, zeta: float = 0.707, k: float = 1.0,
                 eps: float = 1e-4, Gamma_psi=None, gamma_theta: float = 1e8, gamma_beta: float = 2.0,
                 theta_bounds=(400.0, 1.0e4), gamma1: float = 1.0, beta_max: float = 1.0, psi0=None,
                 theta0: float = 1370.0, beta0: float = 0.0):
        super().__init__()
        if mode not in MODES:
            raise ConfigError("controller.mode", f"must be one of {MODES}, got {mode!r}")
        self.mode = mode
        sF = torch.as_tensor(s_F, dtype=torch.float64).reshape(-1)
        if not bool(((sF == 1) | (sF == -1)).all()):
            raise ConfigError("controller.s_F", f"entries must be +1 or -1, got {s_F!r}")
        self.register_buffer("s_F", sF)
        self.omega_n = positive(omega_n, "controller.omega_n")
        self.zeta = positive(zeta, "controller.zeta")
        self.k = nonneg(k, "controller.k")
        self.eps = positive(eps, "controller.eps")
        self.l = 3 if mode == "sqrt" else 2
        if Gamma_psi is None:
            Gamma_psi = [1.0, 1.0, 2.0] if mode == "sqrt" else [1.0, 2.0]
        G = as_tensor(Gamma_psi, "controller.Gamma_psi").reshape(-1)
        if G.numel() != self.l:
            raise ConfigError("controller.Gamma_psi", f"expected {self.l} diagonal gains, got {G.tolist()}")
        self.register_buffer("Gamma_psi", G)
        self.gamma_theta = nonneg(gamma_theta, "controller.gamma_theta")
        self.gamma_beta = nonneg(gamma_beta, "controller.gamma_beta")
        lo, hi = (positive(v, "controller.theta_bounds") for v in theta_bounds)
        if not lo < hi or not lo <= theta0 <= hi:
            raise ConfigError("controller.theta_bounds", f"need θ_min < θ_max with θ0 inside, got {theta_bounds!r}, "
                                                         f"theta0={theta0!r}")
        self.theta_min, self.theta_max = lo, hi
        self.gamma1 = nonneg(gamma1, "controller.gamma1")
        self.beta_max = nonneg(beta_max, "controller.beta_max")
        p0 = torch.zeros(self.l, dtype=torch.float64) if psi0 is None else as_tensor(psi0, "controller.psi0")
        if p0.shape[-1] != self.l:
            raise ConfigError("controller.psi0", f"expected {self.l} entries, got shape {tuple(p0.shape)}")
        self.register_buffer("psi0", p0)
        self.theta0 = float(theta0)
        self.beta0 = float(beta0)

    def bind(self, loop):
        if loop.ref_model is None:
            raise BuildError("controller (Stribeck NLP) needs the reference model (9.70)")
        A_m = loop.ref_model.A_m
        w2, z2w = self.omega_n ** 2, 2 * self.zeta * self.omega_n
        if A_m.shape != (2, 2) or abs(A_m[1, 0].item() + w2) > 1e-9 or abs(A_m[1, 1].item() + z2w) > 1e-9:
            raise BuildError(f"controller omega_n={self.omega_n}, zeta={self.zeta} do not match ref_model.A_m = "
                             f"{A_m.tolist()}")

    def state_decl(self):
        return {"int_e": StateDecl((1,)), "psi": StateDecl((self.l,)), "theta_bar": StateDecl((1,)),
                "beta": StateDecl((1,))}

    def initial_state(self, batch, dtype, device):
        return {"int_e": torch.zeros(1, dtype=dtype), "psi": self.psi0.to(dtype),
                "theta_bar": torch.tensor([self.theta0], dtype=dtype), "beta": torch.tensor([self.beta0], dtype=dtype)}

    def regressor(self, v: Tensor) -> Tensor:
        sg = torch.sign(v)
        if self.mode == "sqrt":
            return torch.stack([sg, v.abs().sqrt() * sg, v], 1)
        return torch.stack([sg, v], 1)

    def output(self, t, s, sig):
        x = self.measurement(sig)
        x_m = sig["x_m"]
        r = sig["r"][:, 0]
        e = x - x_m
        w2, z2w = self.omega_n ** 2, 2 * self.zeta * self.omega_n
        e_c = e[:, 1] + z2w * e[:, 0] + w2 * s["int_e"][:, 0]
        v = x[:, 1]
        phi = self.regressor(v)
        sF = self.s_F
        F_hat = (phi * s["psi"]).sum(1)
        th = s["theta_bar"][:, 0].clamp(self.theta_min, self.theta_max)
        if self.mode in ("minmax", "gradient"):
            f_hat = stribeck_f(v, th)
            F_hat = F_hat + s["beta"][:, 0] * f_hat
            e_eps = dead_zone_error(e_c, self.eps)
            sigma = torch.sign(sF * e_c)
            if self.mode == "minmax":
                a0, w0 = friction_tuning(v, th, sigma, self.theta_min, self.theta_max)
                a0 = self.beta_max * a0
            else:
                a0 = torch.zeros_like(v)
                w0 = -torch.sign(v) * v * v * torch.exp(-th * v * v)
        else:
            f_hat = torch.zeros_like(v)
            e_eps = e_c
            a0 = torch.zeros_like(v)
            w0 = torch.zeros_like(v)
        u_a = -a0 * sat(e_c / self.eps)
        u = -self.k * e_c - (z2w * x[:, 1] + w2 * x[:, 0]) + w2 * r - sF * F_hat + u_a
        return {"u": u.unsqueeze(1), "e": e, "e_c": e_c.unsqueeze(1), "e_eps": e_eps.unsqueeze(1),
                "a0": a0.unsqueeze(1), "omega0": w0.unsqueeze(1), "F_hat": F_hat.unsqueeze(1),
                "theta_hat": th.unsqueeze(1), "f_hat": f_hat.unsqueeze(1), "phi_F": phi, "u_a": u_a.unsqueeze(1)}

    def derivative(self, t, s, sig):
        sF = self.s_F
        e_eps = sig["e_eps"][:, 0]
        out = {"int_e": sig["e"][:, :1], "psi": (sF * e_eps).unsqueeze(1) * sig["phi_F"] * self.Gamma_psi}
        if self.mode in ("minmax", "gradient"):
            tb = s["theta_bar"][:, 0]
            out["theta_bar"] = (sF * self.gamma_theta * e_eps * sig["omega0"][:, 0]
                                - self.gamma1 * (tb - sig["theta_hat"][:, 0])).unsqueeze(1)
            out["beta"] = (sF * self.gamma_beta * e_eps * sig["f_hat"][:, 0]).unsqueeze(1)
        else:
            out["theta_bar"] = torch.zeros_like(s["theta_bar"])
            out["beta"] = torch.zeros_like(s["beta"])
        return out


# ====================================================================== stirred tank reactor (sheet §4.2)

@register("controller", "reactor_nlp")
class ReactorNLPController(Controller):
    """Temperature control of the stirred tank reactor (9.80)–(9.81), sheet §4.2.

    Model ``dT*_m/dt = −k T*_m + k T*_oper`` (9.81); ``e_c = T* − T*_m``; with
    ``f(θ) = θ1 h exp(−θ2/(T* + T_amb)) X1`` (θ1 = κ0, θ2 = κ1 unknown, h known)::

        u = −f(θ̂) − α̂ T* + ρ k T*_oper − a* sat(e_c/ε)
        dθ̄/dt = Γ_θ e_ε ω* − γ₁(θ̄ − θ̂),  θ̂ = Π_box(θ̄)        dα̂/dt = γ_α e_ε T*

    (the chapter scales the pull-back by Γ_θ too; with Γ_θ ~ 10⁶ that term is stiff for an explicit
    step, so its gain γ₁ is separate here — it is zero inside the box either way).

    which makes ``de_c/dt = −k e_c + (1/ρ)[f(θ) − f(θ̂) − α̃ T* − a* sat(e_c/ε)]`` with
    ``α = ρk − q`` (sheet §4.2; the sign of the α̂ law is the Lyapunov-consistent one).
    ``f`` is convex in each θ_i but not jointly: for ``σ = sign(e_c) = +1`` the maximum over the box
    is at a corner (four-vertex LP), for ``σ = −1`` the LP runs over a ``n_grid × n_grid`` grid of
    the box (both solved exactly by :func:`~neuroadapt.laws.minmax.vertex_minmax`; the grid
    under-estimates the continuous maximum by the interpolation error of f between grid points).

    ``mode="linear"``: the linear adaptive comparison on the linearized model,
    ``u = −α̂ T* − b̂ + ρ k T*_oper``, ``dα̂/dt = γ_α e_c T*``, ``db̂/dt = γ_b e_c`` (reaction heat
    as an unknown affine function of T*).

    States ``theta_bar`` (2), ``alpha`` (1), ``b`` (1), ``T_m`` (1, the model 9.81).
    Signals ``u``, ``e`` (e_c), ``e_eps``, ``a0``.

    Status: implemented and checked only for its linear mode in closed loop; the min–max mode's
    σ = −1 grid LP (basis enumeration, ``C(n_grid², 3)`` systems per evaluation) is too slow for
    long eager runs and no reactor claim is judged yet (``papers_repro/annaswamy2001/REPORT.md``).
    """

    def __init__(self, T_oper: float = 50.0, k: float = 0.5, eps: float = 0.05, h: float = 20.0, rho: float = 1.0,
                 T_amb: float = 300.0, theta_bounds=((1.0e4, 4.0e4), (3500.0, 4500.0)), theta0=(1.0e4, 4500.0),
                 Gamma_theta=(1.0e6, 1.0e2), gamma_alpha: float = 1e-3, alpha0: float = 0.0, gamma_b: float = 0.5,
                 mode: str = "minmax", n_grid: int = 4, gamma1: float = 1.0):
        super().__init__()
        self.gamma1 = nonneg(gamma1, "controller.gamma1")
        if mode not in ("minmax", "gradient", "linear"):
            raise ConfigError("controller.mode", f"must be 'minmax', 'gradient' or 'linear', got {mode!r}")
        self.mode = mode
        self.T_oper = float(T_oper)
        self.k = positive(k, "controller.k")
        self.eps = positive(eps, "controller.eps")
        self.h_r = float(h)
        self.rho = positive(rho, "controller.rho")
        self.T_amb = positive(T_amb, "controller.T_amb")
        lo = torch.tensor([b[0] for b in theta_bounds], dtype=torch.float64)
        hi = torch.tensor([b[1] for b in theta_bounds], dtype=torch.float64)
        th0 = as_tensor(theta0, "controller.theta0")
        if not bool((lo < hi).all()) or not bool(((th0 >= lo) & (th0 <= hi)).all()):
            raise ConfigError("controller.theta_bounds", f"need lo < hi and theta0 inside, got {theta_bounds!r}, "
                                                         f"{theta0!r}")
        self.register_buffer("lo", lo)
        self.register_buffer("hi", hi)
        self.register_buffer("theta0", th0)
        self.register_buffer("Gamma_theta", as_tensor(Gamma_theta, "controller.Gamma_theta"))
        self.gamma_alpha = nonneg(gamma_alpha, "controller.gamma_alpha")
        self.alpha0 = float(alpha0)
        self.gamma_b = nonneg(gamma_b, "controller.gamma_b")
        corners = torch.tensor([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]], dtype=torch.float64)
        a1 = torch.linspace(float(lo[0]), float(hi[0]), int(n_grid), dtype=torch.float64)
        a2 = torch.linspace(float(lo[1]), float(hi[1]), int(n_grid), dtype=torch.float64)
        grid = torch.stack(torch.meshgrid(a1, a2, indexing="ij"), -1).reshape(-1, 2)
        self.register_buffer("corners", corners)
        self.register_buffer("grid", grid)

    def bind(self, loop):
        if loop.plant.n_states != 3:
            raise BuildError(f"controller (reactor NLP) needs the 3-state reactor, got {loop.plant.n_states} states")

    def state_decl(self):
        return {"theta_bar": StateDecl((2,)), "alpha": StateDecl((1,)), "b": StateDecl((1,)), "T_m": StateDecl((1,))}

    def initial_state(self, batch, dtype, device):
        return {"theta_bar": self.theta0.to(dtype), "alpha": torch.tensor([self.alpha0], dtype=dtype),
                "b": torch.zeros(1, dtype=dtype), "T_m": torch.zeros(1, dtype=dtype)}

    def f(self, theta: Tensor, x: Tensor) -> Tensor:
        """``θ1 h exp(−θ2/(T* + T_amb)) X1``; ``theta`` ``(B, 2)`` or ``(B, K, 2)``."""
        s = 1.0 / (x[:, 2] + self.T_amb)
        X1 = x[:, 0]
        if theta.ndim == 3:
            s, X1 = s[:, None], X1[:, None]
        return theta[..., 0] * self.h_r * torch.exp(-theta[..., 1] * s) * X1

    def output(self, t, s, sig):
        from ..laws.minmax import vertex_minmax

        x = self.measurement(sig)
        T = x[:, 2]
        e_c = T - s["T_m"][:, 0]
        B = x.shape[0]
        if self.mode == "linear":
            u = -s["alpha"][:, 0] * T - s["b"][:, 0] + self.rho * self.k * self.T_oper
            z = torch.zeros_like(T)
            return {"u": u.unsqueeze(1), "e": e_c.unsqueeze(1), "e_eps": e_c.unsqueeze(1), "a0": z.unsqueeze(1),
                    "omega": torch.zeros(B, 2, dtype=x.dtype)}
        e_eps = dead_zone_error(e_c, self.eps)
        th = torch.maximum(torch.minimum(s["theta_bar"], self.hi), self.lo)
        fh = self.f(th, x)
        sig_ = torch.sign(e_c)
        if self.mode == "minmax":
            Pc = self.corners.expand(B, -1, -1)
            a_p, w_p = vertex_minmax(self.corners, self.f(Pc, x), th, fh, torch.ones_like(T))
            Pg = self.grid.expand(B, -1, -1)
            a_m, w_m = vertex_minmax(self.grid, self.f(Pg, x), th, fh, -torch.ones_like(T))
            pos = (sig_ >= 0).unsqueeze(1)
            a0 = torch.where(sig_ >= 0, a_p, a_m)
            w = torch.where(pos, w_p, w_m)
        else:  # certainty-equivalence gradient
            a0 = torch.zeros_like(T)
            w = torch.stack([fh / th[:, 0], -fh / (T + self.T_amb)], 1)
        u = -fh - s["alpha"][:, 0] * T + self.rho * self.k * self.T_oper - a0 * sat(e_c / self.eps)
        return {"u": u.unsqueeze(1), "e": e_c.unsqueeze(1), "e_eps": e_eps.unsqueeze(1), "a0": a0.unsqueeze(1),
                "omega": w}

    def derivative(self, t, s, sig):
        x = self.measurement(sig)
        T = x[:, 2]
        ee = sig["e_eps"][:, 0]
        out = {"T_m": (-self.k * s["T_m"][:, 0] + self.k * self.T_oper).unsqueeze(1),
               "alpha": (self.gamma_alpha * ee * T).unsqueeze(1)}
        if self.mode == "linear":
            out["theta_bar"] = torch.zeros_like(s["theta_bar"])
            out["b"] = (self.gamma_b * ee).unsqueeze(1)
        else:
            tb = s["theta_bar"]
            th = torch.maximum(torch.minimum(tb, self.hi), self.lo)
            out["theta_bar"] = self.Gamma_theta * ee.unsqueeze(1) * sig["omega"] - self.gamma1 * (tb - th)
            out["b"] = torch.zeros_like(s["b"])
        return out
