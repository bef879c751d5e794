"""Classical joint-space controllers of a robot arm: joint PD and computed torque.

Generic over any plant with ``split(X) -> (q, q̇)`` (computed torque also needs
``inverse_dynamics(q, q̇, q̈)``), e.g. :class:`~neuroadapt.plants.two_link_robot.TwoLinkRobot`; the
usual baselines of an adaptive robot controller.  Both read the reference derivatives
``q_d, q̇_d, q̈_d`` from a command with ``derivatives(t, k)``
(:class:`~neuroadapt.reference.analytic.AnalyticSines`) and write ``u`` and ``e = q − q_d``
(framework convention; a source that writes ``e = q_d − q`` and ``U = 50 e + 15 ė`` means
``U = −50 e − 15 ė`` here).
"""
from __future__ import annotations

import torch

from .._validate import as_tensor
from ..errors import BuildError, ConfigError
from ..registry import register
from .base import Controller

Tensor = torch.Tensor


def _gains(v, name):
    g = as_tensor(v, f"controller.{name}").reshape(-1)
    if (g < 0).any():
        raise ConfigError(f"controller.{name}", f"must be >= 0, got {g.tolist()}")
    return g.reshape(1, -1)


class _JointTracking(Controller):
    def bind(self, loop):
        plant = loop.plant
        ref = loop.reference
        if ref is None or not hasattr(ref, "derivatives"):
            raise BuildError(f"{type(self).__name__} needs a reference with derivatives(t, order) "
                             f"(reference type 'analytic_sines')")
        if not hasattr(plant, "split"):
            raise BuildError(f"{type(self).__name__} needs a plant with split(X) -> (q, q̇) (two_link_robot)")
        self._plant, self._ref = plant, ref

    def _errors(self, t, x):
        q, qd = self._plant.split(x)
        rd = self._ref.derivatives(t, 2).to(x.dtype)
        return q, qd, rd, q - rd[..., 0], qd - rd[..., 1]


@register("controller", "joint_pd")
class JointPD(_JointTracking):
    """``U = −K_p e − K_d ė``, ``e = q − q_d`` (sheet §3.3 "pd": ``K_p = 50``, ``K_d = 15``)."""

    def __init__(self, Kp=50.0, Kd=15.0):
        super().__init__()
        self.register_buffer("Kp", _gains(Kp, "Kp"))
        self.register_buffer("Kd", _gains(Kd, "Kd"))

    def output(self, t, s, sig):
        x = self.measurement(sig)
        _, _, _, e, ed = self._errors(t, x)
        return {"u": -self.Kp.to(x.dtype) * e - self.Kd.to(x.dtype) * ed, "e": e}


@register("controller", "computed_torque")
class ComputedTorque(_JointTracking):
    """``U = M(q) (q̈_d − K_d ė − K_p e) + C(q, q̇) q̇ + G(q)`` on the exact model.

    The closed loop is exactly ``ë + K_d ė + K_p e = 0``.  Defaults ``K_d = λ + η``, ``K_p = λη``
    with ``λ = η = 3`` match the linearised input ``ν`` of the adaptive controller (sheet §2.2).
    """

    def __init__(self, Kp=9.0, Kd=6.0):
        super().__init__()
        self.register_buffer("Kp", _gains(Kp, "Kp"))
        self.register_buffer("Kd", _gains(Kd, "Kd"))

    def bind(self, loop):
        super().bind(loop)
        if not hasattr(loop.plant, "inverse_dynamics"):
            raise BuildError("computed_torque needs plant.inverse_dynamics(q, q̇, q̈)")

    def output(self, t, s, sig):
        x = self.measurement(sig)
        q, qd, rd, e, ed = self._errors(t, x)
        nu = rd[..., 2] - self.Kd.to(x.dtype) * ed - self.Kp.to(x.dtype) * e
        return {"u": self._plant.inverse_dynamics(q, qd, nu.expand_as(q)), "e": e}
