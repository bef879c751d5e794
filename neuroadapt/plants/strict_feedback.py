"""Semi-strict-feedback plants (Yao & Tomizuka 1997, eq. 1; Krstić et al. 1992 when Δ ≡ 0).

    ẋ_i = x_{i+1} + φ0_i(x̄_i, t) + θᵀφ_i(x̄_i, t) + Δ_i(x, t),     1 <= i <= n − 1
    ẋ_n = σ(x, t) u + φ0_n(x, t) + θᵀφ_n(x, t) + Δ_n(x, t),         y = x_1

``φ_i`` (known shape functions, lower-triangular in ``x``), ``φ0_i`` (known drift, zero in
Yao's class; Tao's φ₀ of eq. 10.130 sits in ``φ0_n``) and the input gain ``σ`` are the
*known* part a backstepping controller is designed from; ``θ`` (unknown constant) and
``Δ`` (unknown nonlinearity: ``Δ_i`` may depend on every state — "semi-strict" — only its
bound must be triangular) are the truth the simulation uses and no controller reads.

Shapes: ``t`` a 0-d tensor or ``(B,)``, ``x`` ``(B, n)``; ``phi(t, x) -> (B, n, p)``,
``phi0(t, x) -> (B, n)``, ``sigma(t, x) -> (B,)``, ``Delta(t, x) -> (B, n)``.
"""
from __future__ import annotations

from typing import Callable, Optional

import torch

from .._validate import as_tensor
from ..errors import BuildError, ConfigError
from ..registry import register
from .base import Plant

Tensor = torch.Tensor


@register("plant", "semi_strict_feedback")
class SemiStrictFeedbackPlant(Plant):
    """Plant in semi-strict-feedback form, eq. (1) of Yao & Tomizuka (1997).

    Parameters
    ----------
    n, p : int
        State dimension (relative degree) and number of unknown parameters.
    theta : array (p,) or (B, p)
        True parameters θ (one set per member allowed).
    phi : callable ``(t, x) -> (B, n, p)``
        Known shape functions, row ``i`` is ``φ_{i+1}``; row ``i`` may depend on ``x[:, :i+1]``
        and ``t`` only (checked by :meth:`check_triangular`).  Torch operations only: a
        backstepping controller differentiates it with ``torch.func``.
    Delta : callable ``(t, x) -> (B, n)``, optional
        Unknown nonlinearities/disturbances (default 0: parametric strict-feedback form).
    sigma : callable ``(t, x) -> (B,)``, optional
        Known nonvanishing input gain (default 1).
    phi0 : callable ``(t, x) -> (B, n)``, optional
        Known drift terms (default 0).
    theta_min, theta_max : array (p,), optional
        Known bounds ``Ω_θ`` of Assumption 1 (eq. 2), design data for a robust controller.
    delta_bound : array (n,) or callable ``(t, x) -> (B, n)``, optional
        Known bounds ``δ_i(x̄_i, t) >= |Δ_i|`` of Assumption 1.
    x0 : array (n,) or (B, n)

    Signals written: ``x``, ``y`` (= ``x_1``, shape (B, 1)).
    """

    def __init__(self, n: int, p: int, theta, phi: Callable, Delta: Optional[Callable] = None,
                 sigma: Optional[Callable] = None, phi0: Optional[Callable] = None, theta_min=None, theta_max=None,
                 delta_bound=None, x0=None):
        if isinstance(n, bool) or int(n) != n or int(n) < 1:
            raise ConfigError("plant.n", f"must be an integer >= 1, got {n!r}")
        if isinstance(p, bool) or int(p) != p or int(p) < 1:
            raise ConfigError("plant.p", f"must be an integer >= 1, got {p!r}")
        self.n_states = int(n)
        self.n_inputs = 1
        self.n_outputs = 1
        self.n = int(n)
        self.p = int(p)
        super().__init__(x0)
        th = as_tensor(theta, "plant.theta")
        if th.shape[-1] != self.p or th.ndim not in (1, 2):
            raise ConfigError("plant.theta", f"expected {self.p} entries (or a (B, {self.p}) array), "
                                             f"got shape {tuple(th.shape)}")
        self.register_buffer("theta", th.reshape(-1, self.p))
        for name, fn in (("phi", phi), ("Delta", Delta), ("sigma", sigma), ("phi0", phi0)):
            if fn is not None and not callable(fn):
                raise ConfigError(f"plant.{name}", f"must be a callable (t, x) -> tensor, got {fn!r}")
        self._phi = phi
        self._Delta = Delta
        self._sigma = sigma
        self._phi0 = phi0
        self.theta_min = None if theta_min is None else as_tensor(theta_min, "plant.theta_min").reshape(self.p)
        self.theta_max = None if theta_max is None else as_tensor(theta_max, "plant.theta_max").reshape(self.p)
        if callable(delta_bound) or delta_bound is None:
            self._delta_bound = delta_bound
        else:
            db = as_tensor(delta_bound, "plant.delta_bound")
            if db.ndim == 0:
                db = db.expand(self.n).clone()
            if db.shape != (self.n,) or (db < 0).any():
                raise ConfigError("plant.delta_bound", f"expected {self.n} non-negative bounds, got {db.tolist()}")
            self._delta_bound = db

    # -- known part (what a controller may use) ---------------------------
    def phi(self, t: Tensor, x: Tensor) -> Tensor:
        """Shape functions ``(B, n, p)``."""
        out = self._phi(t, x)
        return out

    @property
    def has_phi0(self) -> bool:
        """True when the plant has a known drift φ0 (else :meth:`phi0` is zero)."""
        return self._phi0 is not None

    @property
    def has_constant_delta_bound(self) -> bool:
        return self._delta_bound is not None and not callable(self._delta_bound)

    def phi0(self, t: Tensor, x: Tensor) -> Tensor:
        """Known drift ``(B, n)`` (zeros by default)."""
        if self._phi0 is None:
            return torch.zeros_like(x)
        return self._phi0(t, x)

    def sigma(self, t: Tensor, x: Tensor) -> Tensor:
        """Input gain ``σ(x, t)`` ``(B,)`` (ones by default)."""
        if self._sigma is None:
            return torch.ones_like(x[:, 0])
        return self._sigma(t, x)

    def delta_bound(self, t: Tensor, x: Tensor) -> Tensor:
        """Known bounds ``δ_i`` ``(B, n)``; a :class:`BuildError` when the plant was given none."""
        if self._delta_bound is None:
            raise BuildError(f"{type(self).__name__} has no delta_bound (Assumption 1); give one to the plant "
                             f"or to the controller")
        if callable(self._delta_bound):
            return self._delta_bound(t, x)
        return self._delta_bound.to(x).expand(x.shape[0], self.n)

    @property
    def has_delta_bound(self) -> bool:
        return self._delta_bound is not None

    # -- truth ------------------------------------------------------------
    def Delta(self, t: Tensor, x: Tensor) -> Tensor:
        """Unknown nonlinearity ``Δ(x, t)`` ``(B, n)`` (zeros by default)."""
        if self._Delta is None:
            return torch.zeros_like(x)
        return self._Delta(t, x)

    def f(self, t, x, u):
        B = x.shape[0]
        phi = self.phi(t, x)
        th = self.theta.to(x)
        drift = torch.einsum("bnp,bp->bn", phi, th.expand(B, self.p)) + self.phi0(t, x) + self.Delta(t, x)
        chain = torch.cat([x[:, 1:], (self.sigma(t, x) * u.reshape(B)).unsqueeze(1)], dim=1)
        return chain + drift

    def h(self, t, x):
        return x[:, :1]

    # -- checks -------------------------------------------------------------
    def check_triangular(self, t: float = 0.37, x=None, tol: float = 1e-12) -> None:
        """Raise :class:`BuildError` unless ``φ_i`` and ``φ0_i`` depend on ``x̄_i`` only (checked at one point).

        The point is ``x`` (default: fixed non-zero values) at time ``t``; the Jacobian
        ``∂φ_i/∂x_j`` must vanish for ``j > i`` (strict-feedback triangularity; Δ may violate
        it, its bound may not).
        """
        n = self.n
        if x is None:
            x = torch.linspace(0.31, 0.83, n, dtype=torch.float64) * torch.tensor(
                [(-1.0) ** k for k in range(n)], dtype=torch.float64)
        x = torch.as_tensor(x, dtype=torch.float64).reshape(1, n)
        tt = torch.as_tensor(t, dtype=torch.float64)
        with torch.no_grad():
            J = torch.func.jacrev(lambda v: self.phi(tt, v)[0])(x)[:, :, 0, :]  # (n, p, n)
            J0 = torch.func.jacrev(lambda v: self.phi0(tt, v)[0])(x)[:, 0, :]  # (n, n)
        for i in range(n - 1):
            bad = J[i, :, i + 1:].abs().max().item()
            bad0 = J0[i, i + 1:].abs().max().item()
            if bad > tol or bad0 > tol:
                raise BuildError(f"plant.phi: φ_{i + 1} (or φ0_{i + 1}) depends on x_j with j > {i + 1} "
                                 f"(|∂/∂x| = {max(bad, bad0):.3g}); the plant is not in strict-feedback form")

    def describe(self):
        d = super().describe()
        d.update({"n": self.n, "p": self.p})
        return d
