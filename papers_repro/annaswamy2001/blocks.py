"""Blocks of the Annaswamy et al. (2001) reproduction: the controllers of the chapter's examples.

* :class:`StribeckNLPController` — the friction compensator of sheet §4.1 (eqs. 9.71–9.74,
  both friction signs ``s_F``), with the comparison laws of Sims 2 and 3 and a plain gradient
  law on the same nonlinear model as modes;
* :class:`ReactorNLPController` — temperature control of the stirred tank reactor (9.80–9.81).

Conventions as in :mod:`neuroadapt.controllers.nlp_adaptive`.  Importing this module registers
``stribeck_nlp`` and ``reactor_nlp`` (controllers).
"""
from __future__ import annotations

import torch

from neuroadapt._validate import as_tensor, nonneg, positive
from neuroadapt.controllers.base import Controller
from neuroadapt.errors import BuildError, ConfigError
from neuroadapt.laws.minmax import dead_zone_error, lemma31, sat, vertex_minmax
from neuroadapt.registry import register
from neuroadapt.sim.block import StateDecl

Tensor = torch.Tensor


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
