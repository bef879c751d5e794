"""Actuator nonlinearities as loop blocks: dead zone, backlash, saturation.

Every actuator is a :class:`~neuroadapt.sim.Block` placed between the controller and the
plant.  The loop applies its actuators in order to the signal ``u_plant`` (which starts as
the controller's held/delayed command ``u_cmd``); each one reads ``u_plant`` and writes the
new ``u_plant``, so ``ClosedLoop(..., actuators=[inverse, DeadZone(...)])`` puts an inverse
in front of a dead zone.  Each also writes its input under its own name (``v_deadzone``,
``v_backlash``, ``v_saturation``), so the record holds every stage of the chain.

Parameters may be one value for all members or one per batch member (shape ``(B,)``), so a
sweep over dead-zone widths is one batched run.
"""
from __future__ import annotations

import torch

from .._validate import as_tensor
from ..errors import BuildError, ConfigError
from ..registry import register
from ..sim.block import Block, StateDecl

Tensor = torch.Tensor


def _member(value, field: str, positive: bool = False, sign: int = 0) -> Tensor:
    """A scalar or ``(B,)`` parameter as a ``(1|B, 1)`` tensor, with its sign checked."""
    v = as_tensor(value, field)
    if v.ndim > 1:
        raise ConfigError(field, f"expected a scalar or one value per batch member, got shape {tuple(v.shape)}")
    v = v.reshape(-1, 1)
    if not torch.isfinite(v).all():
        raise ConfigError(field, f"must be finite, got {v.reshape(-1).tolist()}")
    if positive and (v <= 0).any():
        raise ConfigError(field, f"must be > 0, got {v.reshape(-1).tolist()}")
    if sign > 0 and (v < 0).any():
        raise ConfigError(field, f"must be >= 0, got {v.reshape(-1).tolist()}")
    if sign < 0 and (v > 0).any():
        raise ConfigError(field, f"must be <= 0, got {v.reshape(-1).tolist()}")
    return v


class Actuator(Block):
    """Base of the memoryless actuator maps ``u = N(v)``: subclasses implement :meth:`apply`.

    Reads ``u_plant`` (B, m) as its input ``v``; writes ``u_plant`` = ``N(v)`` and its input
    under :attr:`input_name`.
    """

    input_name = "v_actuator"

    def apply(self, v: Tensor) -> Tensor:
        raise NotImplementedError

    def bind(self, loop) -> None:
        m = getattr(loop.plant, "n_inputs", 1)
        if m != 1 and getattr(self, "scalar_only", False):
            raise BuildError(f"{self.slot}: {type(self).__name__} acts on a scalar input; the plant has {m} inputs")

    def _check_batch(self, B: int, *tensors) -> None:
        for t in tensors:
            if t.shape[0] not in (1, B):
                raise BuildError(f"{self.slot}: a parameter has {t.shape[0]} members, the run has B = {B}")

    def output(self, t, s, sig):
        v = sig["u_plant"]
        return {self.input_name: v, "u_plant": self.apply(v)}


@register("actuator", "dead_zone")
class DeadZone(Actuator):
    """Dead zone with slopes ``m_r, m_l`` and break points ``b_r >= 0 >= b_l`` (Tao 2001, eq. 10.2)::

        u = N(v) = m_r (v − b_r)   if v >= b_r
                   0               if b_l < v < b_r
                   m_l (v − b_l)   if v <= b_l

    It is linear in ``θ* = (m_r, m_r b_r, m_l, m_l b_l)``: ``N(v) = −θ*ᵀω*`` with
    ``ω* = (−χ_r v, χ_r, −χ_l v, χ_l)``, ``χ_r = 1[v >= b_r]``, ``χ_l = 1[v <= b_l]``
    (tao_deadzone_inverse.md §2.1; :meth:`regressor`).

    Parameters
    ----------
    m_r, m_l : float or array (B,)
        Right and left slopes (> 0).
    b_r : float or array (B,)
        Right break point (>= 0), units of ``v``.
    b_l : float or array (B,)
        Left break point (<= 0).

    Acts element-wise on every input channel.  Signals: ``v_deadzone`` (input), ``u_plant``.
    """

    input_name = "v_deadzone"

    def __init__(self, m_r=1.0, m_l=1.0, b_r=0.0, b_l=0.0):
        super().__init__()
        self.register_buffer("m_r", _member(m_r, "actuator.m_r", positive=True))
        self.register_buffer("m_l", _member(m_l, "actuator.m_l", positive=True))
        self.register_buffer("b_r", _member(b_r, "actuator.b_r", sign=1))
        self.register_buffer("b_l", _member(b_l, "actuator.b_l", sign=-1))

    @property
    def theta_star(self) -> Tensor:
        """``θ* = (m_r, m_r b_r, m_l, m_l b_l)`` as ``(1|B, 4)``."""
        return torch.cat([self.m_r, self.m_r * self.b_r, self.m_l, self.m_l * self.b_l], dim=1)

    def indicators(self, v: Tensor):
        """True indicator functions ``(χ_r, χ_l)`` of ``v`` (same shape as ``v``, 0/1 floats)."""
        return (v >= self.b_r).to(v.dtype), (v <= self.b_l).to(v.dtype)

    def regressor(self, v: Tensor) -> Tensor:
        """``ω*(v)`` (B, 4) for a scalar input ``v`` (B, 1): ``N(v) = −θ*ᵀω*``."""
        cr, cl = self.indicators(v)
        return torch.cat([-cr * v, cr, -cl * v, cl], dim=1)

    def apply(self, v: Tensor) -> Tensor:
        right = self.m_r * (v - self.b_r)
        left = self.m_l * (v - self.b_l)
        return torch.where(v >= self.b_r, right, torch.where(v <= self.b_l, left, torch.zeros_like(v)))

    def initial_state(self, batch, dtype, device):
        self._check_batch(batch, self.m_r, self.m_l, self.b_r, self.b_l)
        return {}

    def describe(self) -> dict:
        return {k: getattr(self, k).reshape(-1).tolist() for k in ("m_r", "m_l", "b_r", "b_l")}


@register("actuator", "saturation")
class Saturation(Actuator):
    """Saturation ``u = min(max(v, u_min), u_max)``.

    Parameters
    ----------
    u_max : float or array (B,)
        Upper limit.
    u_min : float or array (B,), optional
        Lower limit (default ``−u_max``); must be below ``u_max``.

    Signals: ``v_saturation`` (input), ``u_plant``.
    """

    input_name = "v_saturation"

    def __init__(self, u_max=1.0, u_min=None):
        super().__init__()
        hi = _member(u_max, "actuator.u_max")
        lo = -hi if u_min is None else _member(u_min, "actuator.u_min")
        if (torch.broadcast_tensors(lo, hi)[0] >= torch.broadcast_tensors(lo, hi)[1]).any():
            raise ConfigError("actuator.u_min", f"must be below u_max = {hi.reshape(-1).tolist()}, "
                                                f"got {lo.reshape(-1).tolist()}")
        self.register_buffer("u_max", hi)
        self.register_buffer("u_min", lo)

    def apply(self, v: Tensor) -> Tensor:
        return torch.minimum(torch.maximum(v, self.u_min.to(v)), self.u_max.to(v))

    def initial_state(self, batch, dtype, device):
        self._check_batch(batch, self.u_max, self.u_min)
        return {}

    def describe(self) -> dict:
        return {"u_max": self.u_max.reshape(-1).tolist(), "u_min": self.u_min.reshape(-1).tolist()}


@register("actuator", "backlash")
class Backlash(Block):
    """Backlash (play operator) with slope ``m`` and gap edges ``b_l <= 0 <= b_r`` (Tao & Kokotović 1996)::

        u(t) = m (v − b_r)   if v moves right and u = m (v − b_r)  (right edge engaged)
               m (v − b_l)   if v moves left  and u = m (v − b_l)  (left edge engaged)
               u(t⁻)         otherwise (inside the gap)

    i.e. ``u = min(max(u⁻, m(v − b_r)), m(v − b_l))`` with ``u⁻`` the output held in memory.
    The memory ``u_mem`` is a discrete state of the block, refreshed with the output at every
    sample instant (every step in continuous mode, every ``Ts`` in sampled mode); inside a step
    the integrator's stages read the memory of the step's start, which is exact while ``v``
    keeps its direction within a step.

    Parameters
    ----------
    m : float or array (B,)
        Slope (> 0).
    b_r : float or array (B,)
        Right edge of the gap (>= 0).
    b_l : float or array (B,)
        Left edge (<= 0).
    u0 : float or array (B,)
        Initial output (memory), default 0; must lie in ``[m(v0 − b_r), m(v0 − b_l)]`` for the
        first input ``v0`` to be a rest point (not checked: the first evaluation engages an edge).

    Scalar input.  State: ``u_mem`` (1,), discrete.  Signals: ``v_backlash``, ``u_plant``.
    """

    scalar_only = True

    def __init__(self, m=1.0, b_r=0.0, b_l=0.0, u0=0.0):
        super().__init__()
        self.register_buffer("m", _member(m, "actuator.m", positive=True))
        self.register_buffer("b_r", _member(b_r, "actuator.b_r", sign=1))
        self.register_buffer("b_l", _member(b_l, "actuator.b_l", sign=-1))
        self.register_buffer("u0", _member(u0, "actuator.u0"))

    def bind(self, loop) -> None:
        m = getattr(loop.plant, "n_inputs", 1)
        if m != 1:
            raise BuildError(f"{self.slot}: Backlash acts on a scalar input; the plant has {m} inputs")

    def state_decl(self):
        return {"u_mem": StateDecl((1,), kind="discrete")}

    def initial_state(self, batch, dtype, device):
        for t in (self.m, self.b_r, self.b_l, self.u0):
            if t.shape[0] not in (1, batch):
                raise BuildError(f"{self.slot}: a parameter has {t.shape[0]} members, the run has B = {batch}")
        return {"u_mem": self.u0.to(dtype=dtype, device=device).expand(batch, 1).clone()}

    def apply(self, v: Tensor, u_mem: Tensor) -> Tensor:
        """Play operator ``min(max(u_mem, m(v − b_r)), m(v − b_l))`` (B, 1)."""
        m = self.m.to(v)
        return torch.minimum(torch.maximum(u_mem, m * (v - self.b_r.to(v))), m * (v - self.b_l.to(v)))

    def output(self, t, s, sig):
        v = sig["u_plant"]
        return {"v_backlash": v, "u_plant": self.apply(v, s["u_mem"])}

    def discrete_update(self, t, s, sig):
        return {"u_mem": self.apply(sig["v_backlash"], s["u_mem"])}

    def describe(self) -> dict:
        return {k: getattr(self, k).reshape(-1).tolist() for k in ("m", "b_r", "b_l", "u0")}
