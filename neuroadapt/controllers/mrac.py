"""Direct model-reference adaptive control with any approximator and any law."""
from __future__ import annotations

import torch

from .._validate import as_tensor
from ..approximators.base import Approximator
from ..errors import ConfigError
from ..laws.base import AdaptiveLaw
from ..sim.block import StateDecl
from ..registry import register
from .base import Controller
from .linear import model_matching


@register("controller", "mrac")
class MRAC(Controller):
    """Direct MRAC: ``u = −K_x x + K_r r − Θᵀ φ(x)``, ``dΘ/dt = law(Θ, φ, e)``, ``e = x − x_m``.

    For the plant ``dx/dt = A x + B (u + Δ(x))`` and reference model ``dx_m/dt = A_m x_m +
    B_m r`` with ``A − B K_x = A_m``, ``B K_r = B_m`` (model matching, Nguyen 2008 eqs. 8–9),
    the error obeys ``de/dt = A_m e − B (Θᵀφ − Δ)``; ``A_c = A_m`` and ``P`` solves
    ``A_mᵀ P + P A_m = −Q`` (eq. 17).  The law receives the context ``{P, B, A_c, Q}``
    (constants) and ``{e}`` (signal).

    Parameters
    ----------
    network : Approximator
        Features ``φ(x)``; its ``n_inputs`` must equal the plant's state size.
    law : AdaptiveLaw
    Q : (n, n), optional
        Lyapunov weight (identity).
    K_x : (m, n), K_r : (m, p), optional
        Baseline gains; computed by model matching from the plant's nominal ``(A, B)`` when omitted.
    Theta0 : (k, m) or (B, k, m), optional
        Initial weights (zeros).

    Signals written: ``u``, ``e``, ``u_ad``, ``phi``.
    """

    #: Signals the controller hands its law (a subclass that provides more extends the tuple).
    law_signals = ("e", "x", "x_m", "r")

    def __init__(self, network: Approximator, law: AdaptiveLaw, Q=None, K_x=None, K_r=None, Theta0=None):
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

    @property
    def has_exact_update(self) -> bool:  # stiff terms or a projection to re-impose after each step
        return self.law.has_stiff or self.law.projection is not None

    def bind(self, loop):
        mm = model_matching(loop, "MRAC", self._K_x, self._K_r, self._Q)
        n, m_in = mm.B.shape
        if self.network.n_inputs != n:
            raise ConfigError("network", f"network input size {self.network.n_inputs} != plant state size {n} "
                                         f"({type(self.network).__name__} vs {type(loop.plant).__name__})")
        for name in ("K_x", "K_r", "P", "B", "Q"):
            self.register_buffer(name, getattr(mm, name))
        self.register_buffer("A_c", mm.A_m)
        self.n_out = m_in
        self.law.bind(mm.law_constants, set(self.law_signals), self.network.n_features, m_in, owner="MRAC")
        shape = (self.network.n_features, m_in)
        th0 = torch.zeros(shape, dtype=torch.float64) if self._Theta0 is None else self._Theta0
        if th0.shape[-2:] != shape:
            raise ConfigError("controller.Theta0", f"expected shape {shape} (features, inputs), got {tuple(th0.shape)}")
        self.register_buffer("Theta0", th0)

    def state_decl(self):
        return {"Theta": StateDecl(tuple(self.Theta0.shape[-2:]))}

    def initial_state(self, batch, dtype, device):
        return {"Theta": self.Theta0.to(dtype=dtype, device=device)}

    reads = ("xhat|x", "x_m", "r")
    writes = ("u", "e", "u_ad", "phi")

    def output(self, t, s, sig):
        x = self.measurement(sig)
        x_m = sig["x_m"]
        r = sig["r"]
        phi = self.network.features(x)
        Theta = s["Theta"]
        u_ad = torch.einsum("bm,bmp->bp", phi, Theta)
        u = -x @ self.K_x.T + r @ self.K_r.T - u_ad
        return {"u": u, "e": x - x_m, "u_ad": u_ad, "phi": phi}

    def _signals(self, sig):
        return {"e": sig["e"], "x": self.measurement(sig), "x_m": sig["x_m"], "r": sig["r"]}

    def derivative(self, t, s, sig):
        return {"Theta": self.law.rate(s["Theta"], sig["phi"], self._signals(sig))}

    def exact_update(self, t, dt, s, sig):
        Theta = s["Theta"]
        if self.law.has_stiff:
            return {"Theta": self.law.exact_update(Theta, sig["phi"], self._signals(sig), dt)}
        return {"Theta": self.law.post_step(Theta)}
