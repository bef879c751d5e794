"""MRAC with concurrent learning: the history stack as state of the loop.

The law is any :class:`~neuroadapt.laws.AdaptiveLaw` with a
:class:`~neuroadapt.laws.ConcurrentLearning` term (Chowdhary & Johnson 2010, eq. 10); this
controller records the stack the term reads.

Model error without a state derivative
--------------------------------------
Concurrent learning needs, for each recorded point, the model error ``Δ_j`` the features
``φ_j`` produced: ``Δ = B⁺(ẋ − A x − B u)`` for ``dx/dt = A x + B (u + Δ)``, which needs ``ẋ``
(the paper smooths the measured state).  Here every signal of that identity passes through the
same first-order filter ``1/(τs + 1)`` — states ``x_f``, ``u_f``, ``φ_f``.  The filter is linear
and time invariant, so ``dx_f/dt = A x_f + B (u_f + Δ_f)``, ``dx_f/dt = (x − x_f)/τ`` exactly, and

    Δ_f = B⁺((x − x_f)/τ − A x_f − B u_f)

is the filtered model error with no differentiation.  For ``Δ = Θ*ᵀφ`` linearity gives
``Δ_f = Θ*ᵀφ_f``: the stack records ``(φ_f, Δ_f)``, which the ideal weights fit exactly (up to
a transient ``∝ e^{−t/τ}`` from the filters' initial states, skipped by ``t_start``).  ``u`` is
the command the controller sent (``u_cmd``): an actuator the controller does not model shows up
as model error.
"""
from __future__ import annotations

from typing import Optional

import torch

from .._validate import nonneg, positive
from ..errors import ConfigError
from ..laws.concurrent_learning import select_slot
from ..registry import register
from ..sim.block import StateDecl
from .mrac import MRAC


@register("controller", "cl_mrac")
class ConcurrentLearningMRAC(MRAC):
    """:class:`MRAC` (``u = −K_x x + K_r r − Θᵀφ``) recording a concurrent-learning history stack.

    Parameters
    ----------
    network, law, Q, K_x, K_r, Theta0
        As for :class:`MRAC`; the law should hold a ``concurrent_learning`` term.
    stack_size : int
        Number ``s`` of recorded points (at least the feature count for full rank).
    tau : float
        Time constant of the model-error filters, s.
    sample_period : float
        Seconds between recording attempts.
    novelty : float
        A point is a candidate only when ``‖φ_f − φ_last‖ ≥ novelty · ‖φ_f‖`` (Chowdhary & Johnson
        2011), ``φ_last`` the last point recorded.
    t_start : float, optional
        No recording before this time (default ``20 τ``, when the filters' start-up transient has
        decayed to ``e^{−20}``).

    States: ``Theta``; continuous filters ``x_f`` (n), ``u_f`` (p), ``phi_f`` (m); discrete stack
    ``Z`` (s, m), ``D`` (s, p), ``mask`` (s,), ``sigma_min`` (1,), ``t_last`` (1,), ``phi_last`` (m,).
    Signals written: those of :class:`MRAC` and ``cl_sigma_min`` (B,) — ``σ_min`` of the stack at the
    last recording attempt (one sample behind the stack).
    """

    law_signals = MRAC.law_signals + ("cl_Phi", "cl_Delta", "cl_mask")

    def __init__(self, network, law, Q=None, K_x=None, K_r=None, Theta0=None, stack_size: int = 20,
                 tau: float = 0.02, sample_period: float = 0.05, novelty: float = 0.05,
                 t_start: Optional[float] = None):
        super().__init__(network, law, Q=Q, K_x=K_x, K_r=K_r, Theta0=Theta0)
        if isinstance(stack_size, bool) or int(stack_size) != stack_size or int(stack_size) < 1:
            raise ConfigError("controller.stack_size", f"must be a positive integer, got {stack_size!r}")
        self.stack_size = int(stack_size)
        self.tau = positive(tau, "controller.tau")
        self.sample_period = positive(sample_period, "controller.sample_period")
        self.novelty = nonneg(novelty, "controller.novelty")
        self.t_start = 20.0 * self.tau if t_start is None else nonneg(t_start, "controller.t_start")

    def bind(self, loop):
        super().bind(loop)
        A, B = loop.plant.nominal_linear_model()
        self.register_buffer("A_nom", A)
        self.register_buffer("B_pinv", torch.linalg.pinv(B))
        self.n_states = A.shape[0]

    def state_decl(self):
        m, p, s = self.network.n_features, self.n_out, self.stack_size
        d = dict(super().state_decl())
        d.update({"x_f": StateDecl((self.n_states,)), "u_f": StateDecl((p,)), "phi_f": StateDecl((m,)),
                  "Z": StateDecl((s, m), "discrete"), "D": StateDecl((s, p), "discrete"),
                  "mask": StateDecl((s,), "discrete"), "sigma_min": StateDecl((1,), "discrete"), "t_last": StateDecl((1,), "discrete"),
                  "phi_last": StateDecl((m,), "discrete")})
        return d

    def initial_state(self, batch, dtype, device):
        m, p, s = self.network.n_features, self.n_out, self.stack_size
        z = dict(dtype=dtype, device=device)
        st = dict(super().initial_state(batch, dtype, device))
        st.update({"x_f": torch.zeros(self.n_states, **z), "u_f": torch.zeros(p, **z), "phi_f": torch.zeros(m, **z),
                   "Z": torch.zeros(s, m, **z), "D": torch.zeros(s, p, **z), "mask": torch.zeros(s, **z),
                   "sigma_min": torch.zeros(1, **z), "t_last": torch.full((1,), -1e9, **z), "phi_last": torch.zeros(m, **z)})
        return st

    def model_error(self, x, s):
        """Filtered model error ``Δ_f = B⁺((x − x_f)/τ − A x_f) − u_f`` ``(B, p)`` (``B⁺B = I``)."""
        x_f, u_f = s["x_f"], s["u_f"]
        xdot_f = (x - x_f) / self.tau
        return (xdot_f - x_f @ self.A_nom.T) @ self.B_pinv.T - u_f

    def output(self, t, s, sig):
        out = super().output(t, s, sig)
        out["cl_sigma_min"] = s["sigma_min"][:, 0]
        return out

    def _signals(self, sig, s=None):
        d = super()._signals(sig)
        if s is not None:
            d.update({"cl_Phi": s["Z"], "cl_Delta": s["D"], "cl_mask": s["mask"]})
        return d

    def derivative(self, t, s, sig):
        x = self.measurement(sig)
        tau = self.tau
        return {"Theta": self.law.rate(s["Theta"], sig["phi"], self._signals(sig, s)),
                "x_f": (x - s["x_f"]) / tau, "u_f": (sig["u_cmd"] - s["u_f"]) / tau,
                "phi_f": (sig["phi"] - s["phi_f"]) / tau}

    def exact_update(self, t, dt, s, sig):
        Theta = s["Theta"]
        if self.law.has_stiff:
            return {"Theta": self.law.exact_update(Theta, sig["phi"], self._signals(sig, s), dt)}
        return {"Theta": self.law.post_step(Theta)}

    def discrete_update(self, t, s, sig):
        x = self.measurement(sig)
        phi = s["phi_f"]
        delta = self.model_error(x, s)
        t_last = s["t_last"][:, 0]
        due = ((t - t_last) >= self.sample_period * (1 - 1e-9)) & (t >= self.t_start)
        pn = torch.linalg.vector_norm(phi, dim=1)
        novel = torch.linalg.vector_norm(phi - s["phi_last"], dim=1) >= self.novelty * pn
        slot, better, sigma = select_slot(s["Z"], s["mask"], phi)
        accept = due & novel & better & (pn > 0)
        idx = torch.arange(self.stack_size, device=phi.device).unsqueeze(0)
        put = (idx == slot.unsqueeze(1)) & accept.unsqueeze(1)  # (B, s)
        return {"Z": torch.where(put.unsqueeze(2), phi.unsqueeze(1), s["Z"]),
                "D": torch.where(put.unsqueeze(2), delta.unsqueeze(1), s["D"]),
                "mask": torch.where(put, torch.ones_like(s["mask"]), s["mask"]),
                "sigma_min": sigma.unsqueeze(1),
                "t_last": torch.where(due.unsqueeze(1), t.expand_as(s["t_last"]).to(s["t_last"].dtype), s["t_last"]),
                "phi_last": torch.where(accept.unsqueeze(1), phi, s["phi_last"])}
