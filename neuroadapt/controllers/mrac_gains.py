"""Direct MRAC that adapts its feedback and feedforward gains as well as the uncertainty weights.

The textbook direct MRAC (Lavretsky & Wise, *Robust and Adaptive Control*, 2013, §9.3, eqs.
9.44–9.47; the "direct" option of Simulink's Model Reference Adaptive Control block):

    plant            dx/dt = A x + B Λ (u + Θ*ᵀ φ(x)),   A unknown, Λ unknown diagonal, sgn Λ known
    reference model  dx_m/dt = A_m x_m + B_m r
    control          u = K̂_xᵀ x + K̂_rᵀ r − Θ̂ᵀ φ(x)

With the matching conditions ``A + B Λ K_x*ᵀ = A_m`` and ``B Λ K_r*ᵀ = B_m`` the error
``e = x − x_m`` obeys ``de/dt = A_m e + B Λ (ΔK_xᵀ x + ΔK_rᵀ r − ΔΘᵀ φ)``.  Stacking
``Ŵ = [K̂_x; K̂_r; Θ̂]`` and the regressor ``ω = [−x; −r; φ(x)]`` gives ``u = −Ŵᵀ ω`` and
``de/dt = A_m e − B Λ ΔWᵀ ω``: exactly the error equation of :class:`~neuroadapt.controllers.MRAC`
with features ``ω``.  So every law of :mod:`neuroadapt.laws` applies unchanged to ``Ŵ``; the
gradient term gives the book's laws

    dK̂_x/dt = −Γ_x x eᵀ P B sgn Λ,   dK̂_r/dt = −Γ_r r eᵀ P B sgn Λ,   dΘ̂/dt = Γ_Θ φ eᵀ P B sgn Λ

and ``V = eᵀPe + tr(ΔWᵀ Γ⁻¹ ΔW |Λ|)`` has ``dV/dt = −eᵀQe`` (a block-diagonal Γ gives the three
gains their own rates).

Unknown B (``input_matrix: ref_model``): when only ``B Λ = B_m D`` with ``D = (K_r*ᵀ)⁻¹``
diagonal is known (the input directions are those of the reference model), the law uses ``B_m``
and ``sgn D`` instead of ``B`` and ``sgn Λ``; then ``de/dt = A_m e − B_m D ΔWᵀω`` and
``V = eᵀPe + tr(ΔWᵀΓ⁻¹ΔW |D|)`` again has ``dV/dt = −eᵀQe``.
"""
from __future__ import annotations

from typing import Optional

import torch

from .._validate import as_tensor
from ..approximators.base import Approximator
from ..errors import BuildError, ConfigError
from ..laws.base import AdaptiveLaw
from ..registry import register
from ..sim.block import StateDecl
from .base import Controller
from .linear import model_matching_gains, reference_setup

INPUT_MATRICES = ("plant", "ref_model")


@register("controller", "mrac_gains")
class MRACGains(Controller):
    """Direct MRAC with adapted ``K̂_x``, ``K̂_r`` and ``Θ̂`` (see the module docstring).

    Parameters
    ----------
    law : AdaptiveLaw
        Law of the stacked weights ``Ŵ = [K̂_x; K̂_r; Θ̂]`` (``(n + q + k, p)``); its features are
        ``ω = [−x; −r; φ(x)]``.  Γ may be a scalar, per member, or an SPD ``(n+q+k, n+q+k)`` matrix.
    network : Approximator, optional
        Features ``φ(x)`` of the matched uncertainty (``k`` features); none: only the gains adapt.
    Q : (n, n), optional
        Lyapunov weight (identity); ``A_mᵀP + P A_m = −Q``.
    input_matrix : {"plant", "ref_model"}
        Matrix the law uses: the plant's nominal ``B`` (known-B case) or the reference model's
        ``B_m`` (unknown-B case, see the module docstring).
    sign : float or (p,)
        ``sgn Λ`` (known-B case) or ``sgn D`` (unknown-B case), each +1 or −1.
    K_x0 : (n, p), K_r0 : (q, p), optional
        Initial gains (the book's transposed convention ``u = K̂_xᵀ x + K̂_rᵀ r``).  When omitted:
        the model-matching gains of the plant's nominal model if it is matchable, else zero.
    Theta0 : (k, p), optional
        Initial uncertainty weights (zero).

    States: ``Theta`` — the stacked ``Ŵ`` ``(n + q + k, p)``.
    Signals written: ``u``, ``e``, ``u_ad`` (``Θ̂ᵀφ``), ``phi`` (``ω``), ``K_x`` ``(B, n·p)``,
    ``K_r`` ``(B, q·p)``.
    """

    def __init__(self, law: AdaptiveLaw, network: Optional[Approximator] = None, Q=None,
                 input_matrix: str = "plant", sign=1.0, K_x0=None, K_r0=None, Theta0=None):
        super().__init__()
        if network is not None and not isinstance(network, Approximator):
            raise ConfigError("network", f"expected an Approximator (features(x)), got {type(network).__name__}")
        if not isinstance(law, AdaptiveLaw):
            raise ConfigError("law", f"expected an AdaptiveLaw, got {type(law).__name__}")
        if input_matrix not in INPUT_MATRICES:
            raise ConfigError("controller.input_matrix", f"must be one of {INPUT_MATRICES}, got {input_matrix!r}")
        sg = as_tensor(sign, "controller.sign").reshape(-1)
        if not bool(((sg == 1) | (sg == -1)).all()):
            raise ConfigError("controller.sign", f"entries must be +1 or -1, got {sg.tolist()}")
        self.network = network
        self.law = law
        self.input_matrix = input_matrix
        self._sign = sg
        self._Q = None if Q is None else as_tensor(Q, "controller.Q", ndim=2)
        self._K_x0 = None if K_x0 is None else as_tensor(K_x0, "controller.K_x0")
        self._K_r0 = None if K_r0 is None else as_tensor(K_r0, "controller.K_r0")
        self._Theta0 = None if Theta0 is None else as_tensor(Theta0, "controller.Theta0")

    @property
    def has_exact_update(self) -> bool:
        return self.law.has_stiff or self.law.projection is not None

    def bind(self, loop):
        A, B, A_m, B_m, Q, P = reference_setup(loop, "mrac_gains", self._Q)
        n, p = B.shape
        q = B_m.shape[1]
        if self.network is not None and self.network.n_inputs != n:
            raise ConfigError("network", f"network input size {self.network.n_inputs} != plant state size {n}")
        if self._sign.numel() not in (1, p):
            raise ConfigError("controller.sign", f"expected 1 or {p} entries, got {self._sign.numel()}")
        sign = self._sign.expand(p).clone()
        if self.input_matrix == "plant":
            B_law = B * sign
        else:
            if q != p:
                raise ConfigError("controller.input_matrix", f"'ref_model' needs as many reference channels as "
                                                             f"inputs; B_m is {tuple(B_m.shape)}, B is {tuple(B.shape)}")
            B_law = B_m * sign
        k = 0 if self.network is None else self.network.n_features
        self.n, self.q, self.k, self.n_out = n, q, k, p
        try:
            Kx, Kr = model_matching_gains(A, B, A_m, B_m)
            Kx0, Kr0 = -Kx.T, Kr.T  # u = −K_x x + K_r r  ⇔  u = K̂_xᵀ x + K̂_rᵀ r
        except BuildError:
            Kx0, Kr0 = torch.zeros(n, p, dtype=torch.float64), torch.zeros(q, p, dtype=torch.float64)
        parts = []
        for name, given, default, shape in (("K_x0", self._K_x0, Kx0, (n, p)), ("K_r0", self._K_r0, Kr0, (q, p)),
                                            ("Theta0", self._Theta0, torch.zeros(k, p, dtype=torch.float64),
                                             (k, p))):
            v = default if given is None else given
            if v.ndim == 1 and p == 1:
                v = v.reshape(-1, 1)
            if tuple(v.shape[-2:]) != shape:
                raise ConfigError(f"controller.{name}", f"expected shape {shape}, got {tuple(v.shape)}")
            parts.append(v if v.ndim == 3 else v.unsqueeze(0))
        Bsz = max(v.shape[0] for v in parts)
        W0 = torch.cat([v.expand(Bsz, -1, -1) for v in parts], dim=1)
        self.register_buffer("W0", W0 if Bsz > 1 else W0[0])
        for name, v in (("P", P), ("B", B_law), ("A_c", A_m.clone()), ("B_m", B_m.clone()), ("Q", Q)):
            self.register_buffer(name, v)
        self.law.bind({"P": P, "B": B_law, "A_c": A_m, "Q": Q}, {"e", "x", "x_m", "r"}, n + q + k, p,
                      owner="mrac_gains")

    def state_decl(self):
        return {"Theta": StateDecl((self.n + self.q + self.k, self.n_out))}

    def initial_state(self, batch, dtype, device):
        return {"Theta": self.W0.to(dtype=dtype, device=device)}

    def regressor(self, x, r):
        """``ω = [−x; −r; φ(x)]`` ``(B, n + q + k)`` and ``φ(x)`` (None without a network)."""
        r = r.expand(x.shape[0], -1)
        if self.network is None:
            return torch.cat([-x, -r], dim=1), None
        phi = self.network.features(x)
        return torch.cat([-x, -r, phi], dim=1), phi

    def output(self, t, s, sig):
        x = self.measurement(sig)
        r = sig["r"]
        W = s["Theta"]
        omega, phi = self.regressor(x, r)
        u = -torch.einsum("bm,bmp->bp", omega, W)
        n, q = self.n, self.q
        if phi is None:
            u_ad = torch.zeros_like(u)
        else:
            u_ad = torch.einsum("bm,bmp->bp", phi, W[:, n + q:])
        B = x.shape[0]
        return {"u": u, "e": x - sig["x_m"], "u_ad": u_ad, "phi": omega,
                "K_x": W[:, :n].reshape(B, -1), "K_r": W[:, n:n + q].reshape(B, -1)}

    def _signals(self, sig):
        return {"e": sig["e"], "x": self.measurement(sig), "x_m": sig["x_m"], "r": sig["r"]}

    def derivative(self, t, s, sig):
        return {"Theta": self.law.rate(s["Theta"], sig["phi"], self._signals(sig))}

    def exact_update(self, t, dt, s, sig):
        W = s["Theta"]
        if self.law.has_stiff:
            return {"Theta": self.law.exact_update(W, sig["phi"], self._signals(sig), dt)}
        return {"Theta": self.law.post_step(W)}

    def ideal_weights(self, A, B_true, Lambda, Theta_star=None):
        """``W* = [K_x*; K_r*; Θ*]`` of a plant ``dx/dt = A x + B Λ (u + Θ*ᵀφ)`` (analysis and tests).

        ``K_x*ᵀ = (BΛ)⁺ (A_m − A)``, ``K_r*ᵀ = (BΛ)⁺ B_m``; ``Lambda`` (p,) the diagonal of Λ.
        """
        BL = torch.as_tensor(B_true, dtype=torch.float64) * torch.as_tensor(Lambda, dtype=torch.float64).reshape(1, -1)
        pinv = torch.linalg.pinv(BL)
        A = torch.as_tensor(A, dtype=torch.float64)
        Kx = (pinv @ (self.A_c - A)).T
        Kr = (pinv @ self.B_m).T
        th = torch.zeros(self.k, self.n_out, dtype=torch.float64) if Theta_star is None else \
            torch.as_tensor(Theta_star, dtype=torch.float64).reshape(self.k, self.n_out)
        return torch.cat([Kx, Kr, th], dim=0)
