"""MRAC that publishes the adaptation signal ``eᵀP B`` of an adaptive actuator inverse.

For the matched-input plant ``ẋ = A x + B(u + Δ(x))`` the input error ``u − u_d`` of an
actuator inverse enters the MRAC error equation as a matched input error,
``ė = A_m e − B(Θᵀφ − Δ) + B(u − u_d)``, so the coefficient of ``u − u_d`` in ``dV/dt`` of
``V = eᵀP e + …`` is ``2 eᵀP B``; with the inverse's ``V_θ`` scaled by the same 2 the
adaptation signal is ``eᵀP B`` (derivation in :mod:`neuroadapt.actuators.adaptive_inverse`).
"""
from __future__ import annotations

from ..actuators.adaptive_inverse import ADAPTATION_SIGNAL
from ..registry import register
from .mrac import MRAC


@register("controller", "mrac_deadzone")
class MRACDeadZone(MRAC):
    """:class:`~neuroadapt.controllers.mrac.MRAC` plus the signal ``dV_du`` = ``eᵀP B`` (B, m).

    Same parameters as ``MRAC``; use it with
    :class:`~neuroadapt.actuators.AdaptiveDeadZoneInverse` in front of a dead zone.
    """

    adaptation_signals = (ADAPTATION_SIGNAL,)

    def output(self, t, s, sig):
        out = super().output(t, s, sig)
        out[ADAPTATION_SIGNAL] = out["e"] @ (self.P @ self.B)
        return out
