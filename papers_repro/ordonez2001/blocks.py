"""Blocks of the Ordóñez & Passino (2001) reproduction: the SISO and MIMO examples of
ordonez_passino_mimo_fuzzy.md §3.1–3.2, as :class:`~neuroadapt.plants.mimo_examples.NormalFormPlant`\ s.

All numbers of the examples are the sheet's **proposed** values (the seed has none).  Importing this
module registers ``siso_normal_form`` and ``mimo_toy`` (plants).
"""
from __future__ import annotations

import torch

from neuroadapt.errors import ConfigError
from neuroadapt.plants.mimo_examples import NormalFormPlant
from neuroadapt.registry import register

Tensor = torch.Tensor


@register("plant", "siso_normal_form")
class SisoNormalForm(NormalFormPlant):
    """SISO example of sheet §3.1 (proposed), relative degree 2, all assumptions hold.

    ``ẋ1 = x2``, ``ẋ2 = α(x) + β(x) u``, ``y = x1`` with
    ``α = −sin x1 − 0.5 x2|x2|``, ``β = 1 + 0.5 cos x1 ∈ [0.5, 1.5]``;
    ``β0 = 0.5``, ``B_β(x) = 0.5 |x2| ≥ |β̇|`` so ``b_d = B_β/β0²`` (P3, SISO form).

    Parameters
    ----------
    x0 : (2,) or (B, 2)
        Initial state, default ``[0.5, 0]``.
    alpha, beta : callable, optional
        Replace ``α(x)`` (``(B, 2) -> (B,)``) and ``β(x)``; used to build test plants with zero
        representation error (sheet claim F3).  With a custom ``beta`` give ``beta0`` and
        ``B_beta`` (``(B, 2) -> (B,)``) too.
    """

    n_states = 2
    n_inputs = 1
    n_outputs = 1
    relative_degree = [2]
    output_states = [[0, 1]]

    def __init__(self, x0=None, alpha=None, beta=None, beta0: float = 0.5, B_beta=None):
        super().__init__([0.5, 0.0] if x0 is None else x0)
        self._alpha = alpha
        self._beta = beta
        self.beta0 = float(beta0)
        self._B_beta = B_beta
        if beta is not None and B_beta is None:
            raise ConfigError("plant.B_beta", "a custom beta(x) needs its rate bound B_beta(x)")

    def alpha(self, x: Tensor) -> Tensor:
        if self._alpha is not None:
            return self._alpha(x)
        return -torch.sin(x[:, 0]) - 0.5 * x[:, 1] * x[:, 1].abs()

    def beta(self, x: Tensor) -> Tensor:
        if self._beta is not None:
            return self._beta(x)
        return 1.0 + 0.5 * torch.cos(x[:, 0])

    def B_beta(self, x: Tensor) -> Tensor:
        """``B_β(x) ≥ |β̇|``: ``0.5 |x2|`` for the default ``β``."""
        if self._B_beta is not None:
            return self._B_beta(x)
        return 0.5 * x[:, 1].abs()

    def io_model(self, x):
        return self.alpha(x).unsqueeze(1), self.beta(x).reshape(-1, 1, 1)

    def b_d(self, x):
        return self.B_beta(x) / self.beta0 ** 2


@register("plant", "mimo_toy")
class MimoToy(NormalFormPlant):
    """MIMO example of sheet §3.2 (proposed): 4 states, 2 inputs, relative degree (2, 2).

    ``X = [x1, x2, x3, x4]``, ``y = (x1, x3)``, ``ÿ = A(X) + B(X) U`` with::

        A = [−sin x1 − 0.5 x2 + 0.5 x3 x4,   −x3 − 0.5 x4|x4| + 0.3 sin x1]
        B = [[2 + 0.5 cos x1, 0.5], [0.5, 1.5 + 0.5 sin x3]]

    ``B`` is symmetric with ``λ_min(B) ≥ 0.5`` (P1, P3).  ``b_d = 2 max(|x2|, |x4|)`` (sheet value):
    ``‖d/dt B⁻¹‖ = ‖B⁻¹ Ḃ B⁻¹‖ ≤ ‖Ḃ‖/λ_min(B)² ≤ 0.5 max(|x2|, |x4|) / 0.25``.
    """

    n_states = 4
    n_inputs = 2
    n_outputs = 2
    relative_degree = [2, 2]
    output_states = [[0, 1], [2, 3]]

    def __init__(self, x0=None):
        super().__init__([0.5, 0.0, 0.0, 0.0] if x0 is None else x0)

    def io_model(self, x):
        x1, x2, x3, x4 = x.unbind(1)
        A = torch.stack([-torch.sin(x1) - 0.5 * x2 + 0.5 * x3 * x4,
                         -x3 - 0.5 * x4 * x4.abs() + 0.3 * torch.sin(x1)], dim=1)
        half = torch.full_like(x1, 0.5)
        Bm = torch.stack([torch.stack([2.0 + 0.5 * torch.cos(x1), half], 1),
                          torch.stack([half, 1.5 + 0.5 * torch.sin(x3)], 1)], 1)
        return A, Bm

    def b_d(self, x):
        return 2.0 * torch.maximum(x[:, 1].abs(), x[:, 3].abs())
