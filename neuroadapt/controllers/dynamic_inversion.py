"""Reference model + PI + dynamic inversion + neural-net augmentation (Nguyen 2008, eqs. 94–107).

The flight-control architecture of Nguyen, Krishnakumar & Boskovic (2008), Section III
(Rysdyk–Calise direct adaptive augmentation), written in neuroadapt's convention
``ε = x − x_m`` (the paper writes ``x_e = x_m − x``) with the adaptive signal entering with a
minus sign:

    desired acceleration   ẋ_d = ẋ_m − K_p ε − K_i ∫ε dt − u_ad                     (97)
    dynamic inversion      u   = B⁻¹ (ẋ_d − A x − G z)                                  (98)
    adaptive signal        u_ad = Θᵀ Φ,  Φ = [φ(x, z); u_{k−1}]                         (97)
    error system           e = [∫ε; ε],  de/dt = A_c e − b (u_ad − f)                   (100–103)
                           A_c = [[0, I], [−K_i, −K_p]],  b = [0; I]
    Lyapunov               A_cᵀ P + P A_c = −Q,  Q = 2 I                                (104)
                           bᵀ P A_c⁻¹ b = −K_i⁻²                                         (106)

with ``A, B, G`` the *nominal* rate model and ``f`` the damage-induced change (eq. 95).
The law sees the context ``{P, B: b, A_c, Q}`` and the signal ``e = [∫ε; ε]`` (6 entries), so
any :class:`~neuroadapt.laws.AdaptiveLaw` applies unchanged; with
``[Gradient(), OptimalControlModification(ν)]`` it is eq. (107),
``dΘ/dt = Γ Φ (eᵀ P b − ν ΦᵀΘ K_i⁻²)`` (the paper's ``−ΓΦ(eᵀPb + νΦᵀΘK_i⁻²)`` for its
``e = −[∫ε; ε]``).
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

import torch

from .._validate import as_tensor
from ..approximators.base import Approximator
from ..errors import BuildError, ConfigError
from ..laws.base import AdaptiveLaw
from ..registry import register
from ..sim.block import StateDecl
from .base import Controller
from .linear import lyapunov_P

Tensor = torch.Tensor


@register("network", "affine")
class AffineFeatures(Approximator):
    """Features ``φ(v) = [v; 1]`` (``n_inputs + 1``): a linear-in-the-inputs network with bias.

    On the aircraft state ``v = [x; z]``, with the previous command appended by
    :class:`DynamicInversionController`, this is the regressor ``Φ = [xᵀ uᵀ zᵀ]ᵀ`` of Nguyen 2008
    eq. (97), the 1 standing in for the trim vector.
    """

    def __init__(self, n_inputs: int, bias: bool = True):
        super().__init__()
        if int(n_inputs) < 1:
            raise ConfigError("network.n_inputs", f"must be >= 1, got {n_inputs!r}")
        self.n_inputs = int(n_inputs)
        self.bias = bool(bias)
        self.n_features = self.n_inputs + (1 if self.bias else 0)

    def features(self, x):
        if not self.bias:
            return x
        return torch.cat([x, torch.ones_like(x[:, :1])], dim=1)


def pi_error_system(K_p, K_i, Q=None):
    """``A_c``, ``b``, ``P`` of the PI error system (eqs. 100–104) for diagonal gains.

    Parameters
    ----------
    K_p, K_i : (k,) or (k, k)
        Proportional and integral gains (positive diagonals).
    Q : (2k, 2k), optional
        Lyapunov weight, ``2 I`` by default (eq. 104).

    Returns
    -------
    A_c : (2k, 2k), b : (2k, k), P : (2k, 2k)
    """
    Kp = as_tensor(K_p, "controller.K_p")
    Ki = as_tensor(K_i, "controller.K_i")
    Kp = torch.diag(Kp) if Kp.ndim == 1 else Kp
    Ki = torch.diag(Ki) if Ki.ndim == 1 else Ki
    k = Kp.shape[0]
    if Kp.shape != (k, k) or Ki.shape != (k, k):
        raise ConfigError("controller.K_i", f"K_p {tuple(Kp.shape)} and K_i {tuple(Ki.shape)} must be square, same size")
    Ac = torch.zeros(2 * k, 2 * k, dtype=torch.float64)
    Ac[:k, k:] = torch.eye(k, dtype=torch.float64)
    Ac[k:, :k] = -Ki
    Ac[k:, k:] = -Kp
    b = torch.zeros(2 * k, k, dtype=torch.float64)
    b[k:] = torch.eye(k, dtype=torch.float64)
    Q = 2.0 * torch.eye(2 * k, dtype=torch.float64) if Q is None else as_tensor(Q, "controller.Q", ndim=2)
    if Q.shape != (2 * k, 2 * k):
        raise ConfigError("controller.Q", f"must be ({2 * k}, {2 * k}), got {tuple(Q.shape)}")
    P = lyapunov_P(Ac, Q)
    return Ac, b, P


@register("controller", "dynamic_inversion")
class DynamicInversionController(Controller):
    """Reference model + PI + dynamic inversion + adaptive augmentation (Nguyen 2008, eqs. 94–107).

    Parameters
    ----------
    law : AdaptiveLaw, optional
        Adaptive law of the augmentation; ``None`` is the PI + dynamic inversion baseline alone.
    network : Approximator, optional
        Features ``φ`` of the plant measurement (rates and trim state; ``n_inputs`` = the plant's state
        size); default :class:`AffineFeatures` (``φ = [x; z; 1]``).
    command_features : bool
        Append the previous-sample command to the features, ``Φ = [φ; u_{k−1}]`` (eq. 97's
        ``Φ = [x; u; z]``; the previous sample avoids an algebraic loop).  Default True.
    omega : (k,), optional
        Axis bandwidths ω_j (rad/s) giving ``k_p = 2ζω``, ``k_i = ω²`` (default
        ``(3.5, 2.5, 2.0)``, roll, pitch, yaw); ignored when ``K_p`` and ``K_i`` are given.
    zeta : float
        Damping ratio of the PI design (1/√2).
    K_p, K_i : (k,) or (k, k), optional
        PI gains (diagonal).
    Q : (2k, 2k), optional
        Lyapunov weight (2 I).
    A, B, G : optional
        Nominal rate model to invert; default ``plant.nominal_rate_model()``.
    rate_index, trim_index : sequence of int, optional
        Where the rates ``x`` and the trim state ``z`` sit in the plant state (default: the
        plant's ``rate_index`` / ``trim_index`` attributes).
    augment : bool or (B,)
        Per member: use the adaptive signal (True) or run the PI baseline (False; Θ frozen).
    Theta0 : (m, k) or (B, m, k), optional
        Initial weights (zeros).

    Signals written: ``u`` (B, k), ``e`` = ``x − x_m`` (B, k), ``e_pi`` = ``[∫ε; ε]`` (B, 2k),
    ``u_ad`` (B, k), ``phi`` (B, m), ``xdot_d`` (B, k).
    State: ``xi`` = ∫ε (continuous), ``Theta`` (continuous), ``u_prev`` (discrete, updated at
    the control samples).
    """

    def __init__(self, law: Optional[AdaptiveLaw] = None, network: Optional[Approximator] = None,
                 omega: Sequence[float] = (3.5, 2.5, 2.0), zeta: float = 1.0 / math.sqrt(2.0), K_p=None, K_i=None,
                 Q=None, A=None, B=None, G=None, rate_index=None, trim_index=None, augment=True, Theta0=None,
                 command_features: bool = True):
        super().__init__()
        if law is not None and not isinstance(law, AdaptiveLaw):
            raise ConfigError("law", f"expected an AdaptiveLaw or None, got {type(law).__name__}")
        if network is not None and not isinstance(network, Approximator):
            raise ConfigError("network", f"expected an Approximator, got {type(network).__name__}")
        self.law = law
        self._network = network
        if (K_p is None) != (K_i is None):
            raise ConfigError("controller.K_i", "give both K_p and K_i, or neither (then omega sets them)")
        if K_p is None:
            w = as_tensor(omega, "controller.omega")
            if w.ndim != 1 or (w <= 0).any():
                raise ConfigError("controller.omega", f"must be a vector of positive bandwidths, got {omega!r}")
            z = float(zeta)
            if not z > 0:
                raise ConfigError("controller.zeta", f"must be > 0, got {zeta!r}")
            K_p, K_i = 2.0 * z * w, w * w
        self.A_c_, self.b_, self.P_ = pi_error_system(K_p, K_i, Q)
        self.k = self.b_.shape[1]
        self.register_buffer("K_p", -self.A_c_[self.k:, self.k:].clone())
        self.register_buffer("K_i", -self.A_c_[self.k:, :self.k].clone())
        if (torch.linalg.eigvalsh(0.5 * (self.K_p + self.K_p.T)) <= 0).any() or (torch.diagonal(self.K_i) <= 0).any():
            raise ConfigError("controller.K_p", "PI gains must be positive")
        self._Q = 2.0 * torch.eye(2 * self.k, dtype=torch.float64) if Q is None else as_tensor(Q, "controller.Q")
        self._ABG = (A, B, G)
        self._rate_index = rate_index
        self._trim_index = trim_index
        self._augment = augment
        self._Theta0 = None if Theta0 is None else as_tensor(Theta0, "controller.Theta0")
        self.command_features = bool(command_features)

    # ------------------------------------------------------------------ build
    @property
    def has_exact_update(self) -> bool:
        return self.law is not None and (self.law.has_stiff or self.law.projection is not None)

    def bind(self, loop):
        plant, ref = loop.plant, loop.ref_model
        if ref is None or not hasattr(ref, "A_m"):
            raise BuildError("controller (dynamic_inversion) needs a reference model with A_m, B_m (ref_model)")
        k = self.k
        if tuple(ref.A_m.shape) != (k, k):
            raise BuildError(f"ref_model.A_m is {tuple(ref.A_m.shape)} but the PI loop has {k} axes")
        ri = self._rate_index if self._rate_index is not None else getattr(plant, "rate_index", None)
        ti = self._trim_index if self._trim_index is not None else getattr(plant, "trim_index", ())
        if ri is None:
            ri = tuple(range(k))
        ri, ti = tuple(int(i) for i in ri), tuple(int(i) for i in ti)
        if len(ri) != k:
            raise BuildError(f"controller.rate_index selects {len(ri)} states but the PI loop has {k} axes")
        if max(ri + ti) >= plant.n_states:
            raise BuildError(f"controller.rate_index/trim_index {ri}/{ti} exceed the plant's {plant.n_states} states")
        A, B, G = self._ABG
        if A is None or B is None or (G is None and ti):
            if not hasattr(plant, "nominal_rate_model"):
                raise BuildError(f"controller (dynamic_inversion): plant {type(plant).__name__} has no "
                                 f"nominal_rate_model(); give A, B, G explicitly")
            A0, B0, G0 = plant.nominal_rate_model()
            A = A0 if A is None else A
            B = B0 if B is None else B
            G = G0 if G is None else G
        A = as_tensor(A, "controller.A", ndim=2)
        B = as_tensor(B, "controller.B", ndim=2)
        G = torch.zeros(k, 0, dtype=torch.float64) if not ti else as_tensor(G, "controller.G", ndim=2)
        if A.shape != (k, k) or B.shape != (k, plant.n_inputs) or G.shape != (k, len(ti)):
            raise BuildError(f"controller: nominal model shapes A {tuple(A.shape)}, B {tuple(B.shape)}, "
                             f"G {tuple(G.shape)} do not fit {k} axes, {plant.n_inputs} inputs, {len(ti)} trim states")
        if B.shape[0] != B.shape[1] or abs(torch.linalg.det(B).item()) < 1e-12:
            raise BuildError(f"controller: dynamic inversion (eq. 98) needs an invertible square B, got {B.tolist()}")
        n_u = B.shape[1]
        net = self._network if self._network is not None else AffineFeatures(plant.n_states)
        if net.n_inputs != plant.n_states:
            raise ConfigError("network", f"input size {net.n_inputs} != the plant's state size {plant.n_states}")
        self.network = net
        self.ri, self.ti = list(ri), list(ti)
        self.register_buffer("A_nom", A)
        self.register_buffer("Binv_T", torch.linalg.inv(B).T.contiguous())
        self.register_buffer("G_nom", G)
        self.register_buffer("A_m", ref.A_m.clone())
        self.register_buffer("B_m", ref.B_m.clone())
        self.register_buffer("A_c", self.A_c_)
        self.register_buffer("b", self.b_)
        self.register_buffer("P", self.P_)
        self.register_buffer("Q", self._Q)
        self.n_u = n_u
        m = net.n_features + (n_u if self.command_features else 0)
        if self.law is not None:
            self.law.bind({"P": self.P, "B": self.b, "A_c": self.A_c, "Q": self.Q}, {"e"}, m, k,
                          owner="DynamicInversionController")
        th0 = torch.zeros(m, k, dtype=torch.float64) if self._Theta0 is None else self._Theta0
        if th0.shape[-2:] != (m, k):
            raise ConfigError("controller.Theta0", f"expected shape {(m, k)}, got {tuple(th0.shape)}")
        self.register_buffer("Theta0", th0)
        aug = torch.as_tensor(self._augment, dtype=torch.float64).reshape(-1)
        self.register_buffer("aug", aug.reshape(-1, 1))
        self.register_buffer("aug3", aug.reshape(-1, 1, 1))
        self._all_aug = bool((aug != 0).all())
        self.__dict__.pop("_mat_cache", None)

    # ------------------------------------------------------------------ block
    def state_decl(self):
        d = {"xi": StateDecl((self.k,)), "u_prev": StateDecl((self.n_u,), "discrete")}
        if self.law is not None:
            d["Theta"] = StateDecl(tuple(self.Theta0.shape[-2:]))
        return d

    def initial_state(self, batch, dtype, device):
        s = {"xi": torch.zeros(self.k, dtype=dtype, device=device),
             "u_prev": torch.zeros(self.n_u, dtype=dtype, device=device)}
        if self.law is not None:
            s["Theta"] = self.Theta0.to(dtype=dtype, device=device)
        return s

    def _mats(self, dtype):
        """Plain-tensor cache of the matrices used every evaluation (avoids module attribute lookups)."""
        c = self.__dict__.get("_mat_cache")
        if c is None or c["dtype"] != dtype:
            k = self.k
            BinvT = self.Binv_T
            n_s = max(self.ri + self.ti) + 1
            # u = (ẋ_d − A x − G z) B⁻¹ᵀ = ẋ_d B⁻¹ᵀ − xs C,  C (n_s, n_u) acting on the full measurement
            C = torch.zeros(n_s, self.n_u, dtype=torch.float64)
            C[self.ri] += self.A_nom.T @ BinvT
            if self.ti:
                C[self.ti] += self.G_nom.T @ BinvT
            cv = lambda M: M.to(dtype).contiguous()  # noqa: E731
            ri_sl = slice(self.ri[0], self.ri[-1] + 1) if self.ri == list(range(self.ri[0], self.ri[-1] + 1)) else self.ri
            ti_sl = (slice(self.ti[0], self.ti[-1] + 1) if self.ti and self.ti == list(range(self.ti[0], self.ti[-1] + 1))
                     else self.ti)
            c = {"dtype": dtype, "AmT": cv(self.A_m.T), "BmT": cv(self.B_m.T), "KpT": cv(self.K_p.T),
                 "KiT": cv(self.K_i.T), "BinvT": cv(BinvT), "C": cv(C), "n_s": n_s, "ri": ri_sl, "ti": ti_sl,
                 "aug": self.aug.to(dtype), "aug3": self.aug3.to(dtype)}
            self.__dict__["_mat_cache"] = c
        return c

    def output(self, t, s, sig):
        c = self._mats(sig["x_m"].dtype)
        xs = self.measurement(sig)
        x = xs[:, c["ri"]]
        z = xs[:, c["ti"]]
        x_m, r = sig["x_m"], sig["r"]
        eps = x - x_m
        xi = s["xi"]
        out = {"e": eps, "e_pi": torch.cat([xi, eps], dim=1)}
        xd = x_m @ c["AmT"] + r @ c["BmT"] - eps @ c["KpT"] - xi @ c["KiT"]
        if self.law is not None:
            phi = self.network.features(xs)
            if self.command_features:
                phi = torch.cat([phi, s["u_prev"]], dim=1)
            u_ad = torch.bmm(phi.unsqueeze(1), s["Theta"]).squeeze(1)
            if not self._all_aug:
                u_ad = u_ad * c["aug"]
            xd = xd - u_ad
            out["u_ad"] = u_ad
            out["phi"] = phi
        out["u"] = xd @ c["BinvT"] - xs[:, :c["n_s"]] @ c["C"]
        out["xdot_d"] = xd
        return out

    def derivative(self, t, s, sig):
        d = {"xi": sig["e"]}
        if self.law is not None:
            rate = self.law.rate(s["Theta"], sig["phi"], {"e": sig["e_pi"]})
            d["Theta"] = rate if self._all_aug else rate * self._mats(rate.dtype)["aug3"]
        return d

    def discrete_update(self, t, s, sig):
        return {"u_prev": sig["u"]}

    def exact_update(self, t, dt, s, sig):
        Theta = s["Theta"]
        if self.law.has_stiff:
            new = self.law.exact_update(Theta, sig["phi"], {"e": sig["e_pi"]}, dt)
        else:
            new = self.law.post_step(Theta)
        if self._all_aug:
            return {"Theta": new}
        return {"Theta": torch.where(self.aug3 > 0, new, Theta)}
