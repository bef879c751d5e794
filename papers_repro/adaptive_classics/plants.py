"""Plants and regressors of the adaptive_classics study (referred to from its configs by import path)."""
from __future__ import annotations

import torch

from neuroadapt.errors import ConfigError
from neuroadapt.plants.base import Plant


class LambdaPlant(Plant):
    """``dx/dt = A x + B λ (u + θ*ᵀ [x, 1])`` with unknown ``A``, ``λ > 0`` and ``θ*``.

    The nominal model a controller sees is ``(A_nom, B)`` (``A_nom`` zero by default): the input
    direction is known, the input effectiveness ``λ`` and the state matrix are not.

    Parameters
    ----------
    A : (n, n)
    B : (n,)
        Known input direction.
    lam : float
        Input effectiveness λ > 0.
    theta : (n + 1,), optional
        Matched uncertainty weights over ``[x, 1]`` (zero).
    A_nom : (n, n), optional
    x0 : (n,) or (B, n)
    """

    n_inputs = 1

    def __init__(self, A, B, lam: float = 1.0, theta=None, A_nom=None, x0=None):
        A = torch.as_tensor(A, dtype=torch.float64)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ConfigError("plant.A", f"must be square, got shape {tuple(A.shape)}")
        self.n_states = A.shape[0]
        super().__init__(x0)
        Bv = torch.as_tensor(B, dtype=torch.float64).reshape(-1, 1)
        if Bv.shape[0] != self.n_states:
            raise ConfigError("plant.B", f"expected {self.n_states} entries, got {Bv.shape[0]}")
        if not float(lam) > 0:
            raise ConfigError("plant.lam", f"must be > 0, got {lam!r}")
        self.register_buffer("A", A)
        self.register_buffer("B", Bv)
        self.lam = float(lam)
        th = torch.zeros(self.n_states + 1) if theta is None else torch.as_tensor(theta, dtype=torch.float64)
        self.register_buffer("theta", th.reshape(-1, 1).to(torch.float64))
        self.register_buffer("A_nom", torch.zeros_like(A) if A_nom is None else torch.as_tensor(A_nom, dtype=torch.float64))

    def f(self, t, x, u):
        phi = torch.cat([x, torch.ones_like(x[:, :1])], 1)
        return x @ self.A.T + (u + phi @ self.theta) @ (self.B * self.lam).T

    def nominal_linear_model(self):
        return self.A_nom.clone(), self.B.clone()


def wing_rock_nonlinear(x: torch.Tensor) -> torch.Tensor:
    """The nonlinear terms of the wing-rock regressor, ``[1, |x1| x2, |x2| x2, x1³]`` (B, 4).

    With the linear terms left to the adapted feedback gain ``K̂_x`` the adaptive-gain MRAC has a
    unique ideal ``[K_x*; K_r*; Θ*]``, so its parameter error is defined.
    """
    x1, x2 = x[:, 0], x[:, 1]
    return torch.stack([torch.ones_like(x1), x1.abs() * x2, x2.abs() * x2, x1 ** 3], dim=1)
