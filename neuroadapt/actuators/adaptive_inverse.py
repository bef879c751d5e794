r"""Adaptive dead-zone inverse (Tao 2001, §10.8; Tao & Kokotović 1994), as a loop block.

The block sits between a controller and a dead-zone actuator:
``ClosedLoop(plant, ctrl, actuators=[AdaptiveDeadZoneInverse(...), DeadZone(...)])``.
It reads the controller's command ``u_d`` (the loop signal ``u_plant`` at its place in the
chain), writes ``v = NI(u_d; θ)`` as the new ``u_plant``, and adapts ``θ`` from an
*adaptation signal* that the controller publishes.

Model and inverse (tao_deadzone_inverse.md §2.1–2.3)
----------------------------------------------------
Dead zone (10.2): ``u = N(v) = −θ*ᵀω*``, ``θ* = (m_r, m_r b_r, m_l, m_l b_l)``.

Inverse (10.10), with ``θ = (θ_1..θ_4)`` and ``b̂_r = θ_2/θ_1``, ``b̂_l = θ_4/θ_3``::

    v = NI(u_d; θ) = (u_d + θ_2)/θ_1   if u_d > 0
                     0                 if u_d = 0
                     (u_d + θ_4)/θ_3   if u_d < 0

    χ̂_r = 1[u_d > 0],  χ̂_l = 1[u_d < 0],   ω = (−χ̂_r v, χ̂_r, −χ̂_l v, χ̂_l),   u_d = −θᵀω.

Control-error model (10.11)::

    u − u_d = (θ − θ*)ᵀω + d_n,
    d_n = (χ_r − χ̂_r) m_r (v − b_r) + (χ_l − χ̂_l) m_l (v − b_l),
    |d_n| <= max(m_r |b̂_r − b_r|, m_l |b̂_l − b_l|),   d_n ≡ 0 when θ = θ*.

Update law (10.146) with the projection (10.36)::

    dθ/dt = g + f,   g = −Γ s ω,

where ``s`` is the adaptation signal: the coefficient of the input error ``u − u_d`` in the
derivative of the controller's Lyapunov function, ``dV/dt = … + s (u − u_d)``.  Substituting
the error model, the inverse adds ``s (θ − θ*)ᵀω + s d_n`` to ``dV/dt``; with
``V_θ = ½ (θ − θ*)ᵀΓ⁻¹(θ − θ*)`` the law makes ``d(V + V_θ)/dt <= (rest) + s d_n``
(the ``θ − θ*`` terms cancel, and ``(θ − θ*)ᵀΓ⁻¹ f <= 0``).

* **Backstepping (Tao 2001, 10.144–10.147).**  ``ż_3 = … + β_0 (u − u_d)`` and ``V ∋ ½ z_3²``,
  so ``s = z_3 β_0`` and the law is ``dθ/dt = −Γ z_3 β_0 ω + f`` (10.146).
* **MRAC on a plant with a matched input** ``ẋ = A x + B(u + Δ(x))``.  The controller
  designs ``u_d = −K_x x + K_r r − Θᵀφ``; the plant receives ``u = u_d + (u − u_d)``, so the
  inverse error enters exactly like the matched uncertainty:
  ``ė = A_m e − B(Θᵀφ − Δ) + B (u − u_d)``, ``e = x − x_m``.  With the MRAC Lyapunov function
  ``V = eᵀP e + tr(Θ̃ᵀΓ_Θ⁻¹Θ̃)`` (law ``dΘ/dt = Γ_Θ φ eᵀP B``), ``dV/dt ∋ 2 eᵀP B (u − u_d)``;
  taking ``2 V_θ`` beside it (both sides scale by 2) the adaptation signal is
  ``s = eᵀP B`` (B, 1) and ``dθ/dt = −Γ (eᵀP B) ω + f``, giving
  ``dV/dt <= −eᵀQ e + 2 eᵀP B d_n``.  :class:`~neuroadapt.controllers.mrac_deadzone.MRACDeadZone`
  publishes it.

A controller publishes the signal under the name :data:`ADAPTATION_SIGNAL` (``"dV_du"``) and
declares it in its attribute ``adaptation_signals`` (a tuple of names); a controller that does
not declares nothing, and the loop fails to build with a :class:`~neuroadapt.errors.BuildError`.

Projection (10.31), (10.35), (10.36)
------------------------------------
Known box ``θ^a <= θ* <= θ^b`` with ``θ^a_1, θ^a_3 > 0`` (the inverse stays defined),
``θ^a_2 >= 0 >= θ^b_4`` (so ``b̂_r >= 0 >= b̂_l``); ``θ(0)`` in the box (10.35);
``f_i = −g_i`` when ``θ_i`` is at a face and ``g_i`` points out, else 0 (needs Γ diagonal).
This is :class:`neuroadapt.laws.BoxProjection`; after each integration step its ``post_step``
re-imposes the box on what the fixed-step integrator did inside the step (a stage
may cross a face before ``f`` switches on), which the block counts (``proj_post``) so a run
shows how often that happened.
"""
from __future__ import annotations


import torch

from .._validate import as_tensor
from ..errors import BuildError, ConfigError
from ..laws.projection import BoxProjection
from ..registry import register
from ..sim.block import Block, StateDecl

Tensor = torch.Tensor

#: Name of the adaptation signal a controller publishes for an adaptive actuator inverse.
ADAPTATION_SIGNAL = "dV_du"


# ------------------------------------------------------------------------------ functions
def dead_zone_inverse(u_d: Tensor, theta: Tensor):
    """Parametrised inverse (10.10): ``(v, ω, χ̂_r, χ̂_l)``.

    Parameters
    ----------
    u_d : Tensor (B, 1)
        Desired actuator output (the controller's command).
    theta : Tensor (B, 4) or (1, 4)
        Estimate ``(θ_1, θ_2, θ_3, θ_4)`` with ``θ_1, θ_3 > 0``.

    Returns
    -------
    v : Tensor (B, 1)
        Applied input.
    omega : Tensor (B, 4)
        Regressor ``(−χ̂_r v, χ̂_r, −χ̂_l v, χ̂_l)``; ``u_d = −θᵀω`` exactly.
    chi_r, chi_l : Tensor (B, 1)
        Estimated indicator functions ``1[u_d > 0]``, ``1[u_d < 0]``.
    """
    th = theta.to(u_d)
    t1, t2, t3, t4 = th[:, 0:1], th[:, 1:2], th[:, 2:3], th[:, 3:4]
    cr = (u_d > 0).to(u_d.dtype)
    cl = (u_d < 0).to(u_d.dtype)
    v = cr * (u_d + t2) / t1 + cl * (u_d + t4) / t3
    omega = torch.cat([-cr * v, cr, -cl * v, cl], dim=1)
    return v, omega, cr, cl


def break_point_estimates(theta: Tensor) -> Tensor:
    """``(b̂_r, b̂_l) = (θ_2/θ_1, θ_4/θ_3)`` (B, 2)."""
    return torch.stack([theta[:, 1] / theta[:, 0], theta[:, 3] / theta[:, 2]], dim=1)


def inverse_error(v: Tensor, u_d: Tensor, chi_r_hat: Tensor, chi_l_hat: Tensor, m_r, m_l, b_r, b_l) -> Tensor:
    """The unparametrised part ``d_n`` of the control-error model (10.11), (B, 1).

    ``d_n = (χ_r − χ̂_r) m_r (v − b_r) + (χ_l − χ̂_l) m_l (v − b_l)`` with the true
    indicators ``χ_r = 1[v >= b_r]``, ``χ_l = 1[v <= b_l]``.  ``m_r, m_l, b_r, b_l`` are the true
    dead-zone parameters (scalars or (B, 1)).
    """
    cr = (v >= b_r).to(v.dtype)
    cl = (v <= b_l).to(v.dtype)
    return (cr - chi_r_hat) * m_r * (v - b_r) + (cl - chi_l_hat) * m_l * (v - b_l)


def inverse_error_bound(theta: Tensor, m_r, m_l, b_r, b_l) -> Tensor:
    """``max(m_r |b̂_r − b_r|, m_l |b̂_l − b_l|)`` (B,): the bound on ``|d_n|`` (sheet §2.3)."""
    bh = break_point_estimates(theta)
    m_r, m_l, b_r, b_l = (torch.as_tensor(a, dtype=theta.dtype).reshape(-1) for a in (m_r, m_l, b_r, b_l))
    return torch.maximum(m_r * (bh[:, 0] - b_r).abs(), m_l * (bh[:, 1] - b_l).abs())


def box_error_bound(theta_a, theta_b, m_r, m_l, b_r, b_l) -> float:
    """Constant bound ``d̄`` on ``|d_n|`` over the whole projection box (sheet §2.3, third item)."""
    a = torch.as_tensor(theta_a, dtype=torch.float64)
    b = torch.as_tensor(theta_b, dtype=torch.float64)
    br_ext = [float(a[1] / b[0]), float(b[1] / a[0])]
    bl_ext = [float(a[3] / a[2]), float(b[3] / b[2]), float(a[3] / b[2]), float(b[3] / a[2])]
    return max(m_r * max(abs(x - b_r) for x in br_ext), m_l * max(abs(x - b_l) for x in bl_ext))


# ------------------------------------------------------------------------------ projection
class DeadZoneParameterBox(BoxProjection):
    """Box ``θ^a <= θ <= θ^b`` of the dead-zone parameters (10.31) with projection (10.36).

    Checks at construction what keeps the inverse defined: ``θ^a_1 > 0``, ``θ^a_3 > 0``,
    ``θ^a_2 >= 0``, ``θ^b_4 <= 0`` (so ``b̂_r >= 0 >= b̂_l``), and ``θ^a < θ^b``.

    Parameters
    ----------
    theta_a, theta_b : array (4,)
        Lower and upper bounds.
    """

    def __init__(self, theta_a, theta_b):
        a = as_tensor(theta_a, "actuator.theta_a").reshape(-1)
        b = as_tensor(theta_b, "actuator.theta_b").reshape(-1)
        if a.shape != (4,):
            raise ConfigError("actuator.theta_a", f"expected 4 bounds (θ_1..θ_4), got {a.tolist()}")
        if b.shape != (4,):
            raise ConfigError("actuator.theta_b", f"expected 4 bounds (θ_1..θ_4), got {b.tolist()}")
        if not (a[0] > 0 and a[2] > 0):
            raise ConfigError("actuator.theta_a", f"slope bounds θ^a_1, θ^a_3 must be > 0 (10.31), got {a.tolist()}")
        if a[1] < 0:
            raise ConfigError("actuator.theta_a", f"θ^a_2 must be >= 0 so that b̂_r >= 0, got {a.tolist()}")
        if b[3] > 0:
            raise ConfigError("actuator.theta_b", f"θ^b_4 must be <= 0 so that b̂_l <= 0, got {b.tolist()}")
        super().__init__(a, b)
        self.bind(1, 4)

    def active(self, theta: Tensor, g: Tensor) -> Tensor:
        """Mask (B, 4): where ``f_i = −g_i`` (a face reached with ``g_i`` pointing out)."""
        lo, hi = self.low.to(theta), self.high.to(theta)
        return ((theta >= hi) & (g > 0)) | ((theta <= lo) & (g < 0))

    def f(self, theta: Tensor, g: Tensor) -> Tensor:
        """``f`` of (10.36) (B, 4)."""
        return torch.where(self.active(theta, g), -g, torch.zeros_like(g))

    def check_initial(self, theta0: Tensor, field: str = "actuator.theta0") -> None:
        """(10.35): ``θ(0)`` in the box, else :class:`ConfigError`."""
        if not bool(self.contains(theta0.reshape(-1, 4)).all()):
            raise ConfigError(field, f"θ(0) must lie in the box [{self.low.tolist()}, {self.high.tolist()}] "
                                     f"(10.35), got {theta0.tolist()}")


def _gamma_diag(value, field: str) -> Tensor:
    """Γ as its diagonal ``(1|B, 4)``.

    Accepted: a scalar; ``(4,)`` (the diagonal); ``(B,)`` with ``B != 4`` or ``(B, 1)`` (one scalar per
    member; use ``(B, 1)`` when ``B = 4``); ``(B, 4)`` (a diagonal per member); a diagonal ``(4, 4)``.
    """
    G = as_tensor(value, field)
    per_member = G.ndim == 2 and G.shape[1] == 1
    if per_member:
        G = G.expand(-1, 4).clone()
    elif G.ndim == 0:
        G = G.expand(4).reshape(1, 4)
    elif G.ndim == 1 and G.shape[0] == 4:
        G = G.reshape(1, 4)
    elif G.ndim == 1:
        G = G.reshape(-1, 1).expand(-1, 4).clone()
    elif G.ndim == 2 and G.shape == (4, 4) and not per_member:
        if (G - torch.diag(torch.diagonal(G))).abs().max() > 0:
            raise ConfigError(field, "the box projection (10.36) needs a diagonal Γ")
        G = torch.diagonal(G).reshape(1, 4)
    elif not (G.ndim == 2 and G.shape[1] == 4):
        raise ConfigError(field, f"expected a scalar, (4,), (B,), (B, 4) or a diagonal (4, 4); got shape "
                                 f"{tuple(G.shape)}")
    if (G < 0).any() or not torch.isfinite(G).all():
        raise ConfigError(field, f"must be >= 0 (0 freezes the inverse), got {G.tolist()}")
    return G


# ------------------------------------------------------------------------------ block
@register("actuator", "adaptive_dead_zone_inverse")
class AdaptiveDeadZoneInverse(Block):
    """Adaptive dead-zone inverse ``v = NI(u_d; θ)`` with the law (10.146) and projection (10.36).

    Parameters
    ----------
    theta_a, theta_b : array (4,)
        Parameter box (10.31) for ``θ* = (m_r, m_r b_r, m_l, m_l b_l)``.
    theta0 : array (4,) or (B, 4)
        Initial estimate, inside the box (10.35).
    Gamma : scalar, (4,), (B,) (B != 4), (B, 1), (B, 4) or diagonal (4, 4)
        Adaptation gain (diagonal, >= 0); 0 gives a fixed inverse ``θ ≡ θ(0)`` (per member).  A
        ``(4,)`` vector is the diagonal shared by all members; per-member scalars for ``B = 4`` members
        are ``(4, 1)``.
    enabled : bool or array (B,) of bool
        Members where the inverse acts; a disabled member passes ``v = u_d`` (no inverse) and
        does not adapt.  So "adaptive / fixed / exact / no inverse" is one batched run.
    signal : str
        Name of the controller's adaptation signal (default :data:`ADAPTATION_SIGNAL`).

    Reads ``u_plant`` (B, 1) as ``u_d`` and the adaptation signal ``s`` (B, 1) or (B,).
    Writes ``u_d`` (B, 1), ``v`` (B, 1), ``u_plant`` = ``v``, ``omega`` (B, 4), ``chi_hat`` (B, 2),
    ``b_hat`` (B, 2) = ``(b̂_r, b̂_l)``, ``theta_rate`` (B, 4) = ``dθ/dt``, ``proj_active`` (B,)
    = number of components where ``f ≠ 0``.  State: ``theta`` (4,).

    Build errors: the controller does not declare ``signal`` in its ``adaptation_signals``; the
    plant has more than one input.
    """

    has_exact_update = True

    def __init__(self, theta_a, theta_b, theta0, Gamma=1.0, enabled=True, signal: str = ADAPTATION_SIGNAL):
        super().__init__()
        self.box = DeadZoneParameterBox(theta_a, theta_b)
        th0 = as_tensor(theta0, "actuator.theta0")
        if th0.shape[-1] != 4 or th0.ndim not in (1, 2):
            raise ConfigError("actuator.theta0", f"expected 4 entries or (B, 4), got shape {tuple(th0.shape)}")
        th0 = th0.reshape(-1, 4)
        self.box.check_initial(th0)
        self.register_buffer("theta0", th0)
        self.register_buffer("Gamma", _gamma_diag(Gamma, "actuator.Gamma"))
        en = torch.as_tensor(enabled)
        if en.dtype != torch.bool:
            raise ConfigError("actuator.enabled", f"expected a bool or one bool per member, got {enabled!r}")
        self.register_buffer("enabled", en.reshape(-1, 1))
        if not isinstance(signal, str) or not signal:
            raise ConfigError("actuator.signal", f"expected a signal name, got {signal!r}")
        self.signal = signal
        self.post_corrections = 0

    # ------------------------------------------------------------------ build
    def bind(self, loop) -> None:
        ctrl = loop.controller
        provided = tuple(getattr(ctrl, "adaptation_signals", ()) or ())
        if self.signal not in provided:
            raise BuildError(f"{self.slot or 'actuator'}: the adaptive dead-zone inverse adapts from the "
                             f"controller's adaptation signal {self.signal!r} (the coefficient of u − u_d in "
                             f"dV/dt, e.g. z_3 β_0 for Tao's backstepping, eᵀPB for MRAC); controller "
                             f"{type(ctrl).__name__} provides {list(provided) or 'none'} (use TaoBackstepping, "
                             f"MRACDeadZone, or declare adaptation_signals on your controller)")
        m = getattr(loop.plant, "n_inputs", 1)
        if m != 1:
            raise BuildError(f"{self.slot}: the dead-zone inverse acts on a scalar input; the plant has {m}")

    def state_decl(self):
        return {"theta": StateDecl((4,))}

    def initial_state(self, batch, dtype, device):
        for name in ("theta0", "Gamma", "enabled"):
            if getattr(self, name).shape[0] not in (1, batch):
                raise BuildError(f"actuator.{name}: has {getattr(self, name).shape[0]} members, the run has "
                                 f"B = {batch}")
        self.post_corrections = 0
        return {"theta": self.theta0.to(dtype=dtype, device=device).expand(batch, 4).clone()}

    # ------------------------------------------------------------------ law
    def rate(self, theta: Tensor, s: Tensor, omega: Tensor):
        """``(dθ/dt, g, active)``: (10.146) with (10.36); ``s`` (B,) adaptation signal."""
        g = -self.Gamma.to(theta) * s.reshape(-1, 1) * omega
        g = torch.where(self.enabled, g, torch.zeros_like(g))
        act = self.box.active(theta, g)
        return torch.where(act, torch.zeros_like(g), g), g, act

    def output(self, t, s, sig):
        u_d = sig["u_plant"]
        theta = s["theta"]
        v, omega, cr, cl = dead_zone_inverse(u_d, theta)
        en = self.enabled
        v = torch.where(en, v, u_d)
        omega = torch.where(en, omega, torch.zeros_like(omega))
        out = {"u_d": u_d, "v": v, "u_plant": v, "omega": omega, "chi_hat": torch.cat([cr, cl], dim=1),
               "b_hat": break_point_estimates(theta)}
        if self.signal in sig:
            rate, _, act = self.rate(theta, sig[self.signal], omega)
            out["theta_rate"] = rate
            out["proj_active"] = act.sum(1).to(theta.dtype)
        return out

    def derivative(self, t, s, sig):
        if "theta_rate" in sig:
            return {"theta": sig["theta_rate"]}
        rate, _, _ = self.rate(s["theta"], sig[self.signal], sig["omega"])
        return {"theta": rate}

    def exact_update(self, t, dt, s, sig):
        th = s["theta"]
        new = self.box.post_step(th)
        if bool((new != th).any()):
            self.post_corrections += int((new != th).any(1).sum())
        return {"theta": new}

    def describe(self) -> dict:
        return {"theta_a": self.box.low.tolist(), "theta_b": self.box.high.tolist(),
                "theta0": self.theta0.tolist(), "Gamma": self.Gamma.tolist(),
                "enabled": self.enabled.reshape(-1).tolist(), "signal": self.signal}
