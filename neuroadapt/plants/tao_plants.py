"""Plants of Tao (2001), §10.8: the parametric-strict-feedback class (10.130).

    ẋ_1 = x_2 + θ_s*ᵀφ_1(x_1)
    ẋ_2 = x_3 + θ_s*ᵀφ_2(x_1, x_2)
    ẋ_3 = φ_0(x) + θ_s*ᵀφ_3(x) + β_0(x) u,      u = N(v),   y = x_1

is :class:`~neuroadapt.plants.strict_feedback.SemiStrictFeedbackPlant` with ``n = 3``,
``Δ ≡ 0``, the known drift ``φ0 = (0, 0, φ_0)`` and the input gain ``σ = β_0``.  The
actuator nonlinearity ``N`` is not part of the plant: it is an actuator block of the loop
(:mod:`neuroadapt.actuators`), so the plant reads the actuator output ``u`` as ``u_plant``.
"""
from __future__ import annotations

import torch

from ..registry import register
from .strict_feedback import SemiStrictFeedbackPlant

Tensor = torch.Tensor


@register("plant", "tao_example")
class TaoExample(SemiStrictFeedbackPlant):
    """The proposed example of tao_deadzone_inverse.md §3 (``n_s = 2``)::

        ẋ_1 = x_2 + 0.5 x_1²
        ẋ_2 = x_3 − sin x_2
        ẋ_3 = −x_1 + x_2 cos x_1 − x_3 + (1 + 0.5 cos x_1) u

    ``θ_s* = (0.5, −1)``, ``φ_1 = (x_1², 0)``, ``φ_2 = (0, sin x_2)``, ``φ_3 = (0, x_3)``,
    ``φ_0 = −x_1 + x_2 cos x_1``, ``β_0 = 1 + 0.5 cos x_1 ∈ [0.5, 1.5]`` (Assumption A4 with
    ``b_1 = 0.4``, ``b_2 = 1.6``).  Proposed, not from the source: the example of Tian & Tao
    (1996) could not be located.

    Parameters
    ----------
    theta : array (2,) or (B, 2)
        True ``θ_s*`` (default (0.5, −1)).
    x0 : array (3,) or (B, 3)
        Initial state (default 0).
    """

    THETA_S = (0.5, -1.0)

    def __init__(self, theta=THETA_S, x0=(0.0, 0.0, 0.0)):
        super().__init__(3, 2, theta, self._phi_fn, sigma=self._beta0_fn, phi0=self._phi0_fn, x0=x0)

    @staticmethod
    def _phi_fn(t: Tensor, x: Tensor) -> Tensor:
        """``[φ_1; φ_2; φ_3]`` (B, 3, 2) (written with few operations: it is differentiated twice)."""
        x1 = x[:, 0]
        z = torch.zeros_like(x1)
        return torch.stack([x1 * x1, z, z, torch.sin(x[:, 1]), z, x[:, 2]], dim=1).reshape(-1, 3, 2)

    @staticmethod
    def _phi0_fn(t: Tensor, x: Tensor) -> Tensor:
        """Known drift ``(0, 0, φ_0)`` (B, 3), ``φ_0 = −x_1 + x_2 cos x_1``."""
        z = torch.zeros_like(x[:, 0])
        return torch.stack([z, z, -x[:, 0] + x[:, 1] * torch.cos(x[:, 0])], dim=1)

    @staticmethod
    def _beta0_fn(t: Tensor, x: Tensor) -> Tensor:
        """Input gain ``β_0 = 1 + 0.5 cos x_1`` (B,)."""
        return 1.0 + 0.5 * torch.cos(x[:, 0])

    def f(self, t, x, u):
        """(10.130) for this example written out (the generic ``SemiStrictFeedbackPlant.f``, same values)."""
        B = x.shape[0]
        th = self.theta.to(x).expand(B, 2)
        x1, x2, x3 = x[:, 0], x[:, 1], x[:, 2]
        tb = th[:, 1]
        d3 = self._beta0_fn(t, x) * u.reshape(B) + (tb * x3 + (-x1 + x2 * torch.cos(x1)))
        out = torch.stack([x2 + th[:, 0] * (x1 * x1), x3 + tb * torch.sin(x2), d3], dim=1)
        if self._Delta is not None:
            out = out + self._Delta(t, x)
        return out

    def beta0(self, x: Tensor) -> Tensor:
        """``β_0(x)`` (B,)."""
        return self._beta0_fn(None, x)
