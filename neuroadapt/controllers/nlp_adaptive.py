"""Min–max adaptive control of nonlinearly parametrized (NLP) systems.

Annaswamy et al. (2001), ch. 9 of *Adaptive Control Systems*; ``papers/annaswamy_nlp_minmax.md``.

* :class:`NLPAdaptiveController` — the general controller of sheet §2 (eqs. 9.43–9.52) for
  any plant of the class (9.1)
  ``dX_p/dt = A_p(p) X_p + b_p [u + Σ_i f_i(φ_i, θ_i) + φᵀψ]`` with reference model
  ``dX_m/dt = A_m X_m + b_m r``, ``b_m = α b_p``, ``A_p(p) + b_m g(p)ᵀ = A_m``.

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
from ..laws.minmax import dead_zone_error, minmax_scalar, sat
from ..registry import register
from ..sim.block import StateDecl
from .base import Controller

Tensor = torch.Tensor

__all__ = ["NLPTerm", "NLPAdaptiveController", "composite_error_gain"]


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
