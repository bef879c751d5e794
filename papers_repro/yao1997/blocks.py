"""Blocks of the Yao & Tomizuka (1997) reproduction: the n = 2 example plant of §5.

Importing this module registers ``yao_tomizuka_example`` (plant).
"""
from __future__ import annotations

import torch

from neuroadapt._validate import as_tensor
from neuroadapt.errors import ConfigError
from neuroadapt.plants.strict_feedback import SemiStrictFeedbackPlant
from neuroadapt.registry import register

Tensor = torch.Tensor


def _per_member(value, field: str) -> Tensor:
    """A scalar or a ``(B,)`` array as a ``(1|B,)`` tensor."""
    v = as_tensor(value, field)
    if v.ndim > 1:
        raise ConfigError(field, f"expected a scalar or one value per batch member, got shape {tuple(v.shape)}")
    return v.reshape(-1)


@register("plant", "yao_tomizuka_example")
class YaoTomizukaExample(SemiStrictFeedbackPlant):
    """The n = 2 example of Yao & Tomizuka (1997), §5 (yao_tomizuka_arc.md §5.1)::

        ẋ_1 = x_2 + θ_1 x_1² + d_1 sin(r_1 x_2)
        ẋ_2 = u + θ_2 (x_1² + x_2²) sin²t + d_2 cos(r_2 x_1 x_2)

    ``φ_1 = [x_1², 0]``, ``φ_2 = [0, (x_1² + x_2²) sin^k t]`` with ``k = 2`` (the sheet's reading,
    G3) or ``k = 1``.  ``Δ_1`` depends on ``x_2``: semi-strict, not strict, feedback.

    Parameters
    ----------
    d1, d2 : float or array (B,)
        Disturbance amplitudes (per member allowed); the paper's cases are 0, 0.02 and 2.
    theta : array (2,) or (B, 2)
        True parameters (default (−2, −3)).
    r1, r2 : float
        Frequencies of the disturbances (2, 3).
    sin_power : {1, 2}
        Exponent of ``sin t`` in ``φ_2`` (2).
    x0 : array (2,) or (B, 2)
        Initial state (not stated in the paper; default (0, 0), G1).

    Design data (Assumption 1): ``Ω_θ = [−3, 0] × [−4, 0]``; ``δ_i = d_iM = 2``.
    """

    THETA_MIN = (-3.0, -4.0)
    THETA_MAX = (0.0, 0.0)
    D_MAX = (2.0, 2.0)

    def __init__(self, d1=0.0, d2=0.0, theta=(-2.0, -3.0), r1: float = 2.0, r2: float = 3.0, sin_power: int = 2,
                 x0=(0.0, 0.0)):
        if sin_power not in (1, 2):
            raise ConfigError("plant.sin_power", f"must be 1 or 2, got {sin_power!r}")
        self.sin_power = int(sin_power)
        super().__init__(2, 2, theta, self._phi_fn, Delta=self._Delta_fn, theta_min=self.THETA_MIN,
                         theta_max=self.THETA_MAX, delta_bound=self.D_MAX, x0=x0)
        self.register_buffer("d1", _per_member(d1, "plant.d1"))
        self.register_buffer("d2", _per_member(d2, "plant.d2"))
        self.r1 = float(r1)
        self.r2 = float(r2)

    def _phi_fn(self, t, x):
        # [[x1², 0], [0, (x1² + x2²) sin^k t]], written with few operations (it is differentiated
        # inside the controller at every evaluation)
        sq = x * x
        s = torch.sin(t)
        if self.sin_power == 2:
            s = s * s
        x1s = sq[:, 0]
        z = torch.zeros_like(x1s)
        return torch.stack([x1s, z, z, sq.sum(1) * s], dim=1).reshape(-1, 2, 2)

    def _Delta_fn(self, t, x):
        x1, x2 = x[:, 0], x[:, 1]
        d1 = self.d1.to(x)
        d2 = self.d2.to(x)
        return torch.stack([d1 * torch.sin(self.r1 * x2), d2 * torch.cos(self.r2 * x1 * x2)], dim=1)
