"""Takagi–Sugeno fuzzy network with rule consequents linear in given functions ``z(x)``.

ordonez_passino_mimo_fuzzy.md §2.1::

    f(x) = Σ_i c_i μ_i(x) / Σ_i μ_i(x),      c_i = a_{i,0} + a_{i,1} z_1(x) + … + a_{i,m−1} z_{m−1}(x)

is linear in the consequent parameters: with ``ξ = μ / Σμ`` and ``z̄ = [1, z_1, …, z_{m−1}]``,
``f = ξᵀ A_c z̄ = θᵀ ζ``, ``ζ = ξ ⊗ z̄`` (Kronecker product), ``θ = [a_{1,0}, …, a_{1,m−1},
a_{2,0}, …, a_{R,m−1}]``.  The network is therefore an :class:`Approximator` whose features
are ``ζ`` and whose parameters every law of :mod:`neuroadapt.laws` adapts online.
``m = 1`` (no ``z``) is the singleton-consequent fuzzy system of
:class:`~neuroadapt.approximators.FuzzyBasis`.
"""
from __future__ import annotations

from typing import Callable, Optional, Sequence, Union

import torch

from ..errors import ConfigError
from ..registry import register
from .base import Approximator
from .fuzzy import FuzzyBasis

Tensor = torch.Tensor


class TakagiSugeno(Approximator):
    """First-order (or higher) Takagi–Sugeno network ``θᵀ (ξ(x) ⊗ [1, z(x)])``.

    Parameters
    ----------
    premises : FuzzyBasis
        Rule premises (memberships on a grid, product t-norm); ``R = premises.n_rules``.
    z : callable, "linear", "constant" or None
        Consequent regressors: a torch function ``(B, n) -> (B, m − 1)``; ``"linear"`` for
        ``z(x) = x[z_inputs]`` (the usual first-order T–S); ``"constant"`` / ``None`` for ``m = 1``.
    n_z : int, optional
        Number ``m − 1`` of consequent regressors, required for a callable ``z``.
    z_inputs : sequence of int, optional
        Entries of ``x`` used by ``z = "linear"`` (all of ``x`` by default).
    n_inputs : int, optional
        Size of ``x`` (default ``premises.n_inputs``).

    Attributes
    ----------
    n_rules : int
        ``R``.
    n_consequent : int
        ``m`` (with the constant 1).
    n_features : int
        ``R · m``.
    """

    def __init__(self, premises: FuzzyBasis, z: Union[str, Callable[[Tensor], Tensor], None] = "linear",
                 n_z: Optional[int] = None, z_inputs: Optional[Sequence[int]] = None, n_inputs: Optional[int] = None):
        super().__init__()
        if not isinstance(premises, FuzzyBasis):
            raise ConfigError("network.premises", f"expected a FuzzyBasis, got {type(premises).__name__}")
        self.premises = premises
        self.n_inputs = int(n_inputs) if n_inputs is not None else premises.n_inputs
        if self.n_inputs < premises.n_inputs:
            raise ConfigError("network.n_inputs", f"is {self.n_inputs} but the premises read {premises.n_inputs} inputs")
        if z is None or z == "constant":
            self.z_fn = None
            n_z = 0
            self.z_kind = "constant"
        elif z == "linear":
            idx = list(range(self.n_inputs)) if z_inputs is None else [int(i) for i in z_inputs]
            if any(i < 0 or i >= self.n_inputs for i in idx):
                raise ConfigError("network.z_inputs", f"indices must lie in [0, {self.n_inputs}), got {idx}")
            self.z_inputs = idx
            self.z_fn = None
            n_z = len(idx)
            self.z_kind = "linear"
        elif callable(z):
            if n_z is None or int(n_z) < 1:
                raise ConfigError("network.n_z", f"a callable z needs its output size n_z >= 1, got {n_z!r}")
            self.z_fn = z
            n_z = int(n_z)
            self.z_kind = "callable"
        else:
            raise ConfigError("network.z", f"expected 'linear', 'constant', None or a callable, got {z!r}")
        self.n_rules = premises.n_rules
        self.n_consequent = n_z + 1
        self.n_features = self.n_rules * self.n_consequent

    # ------------------------------------------------------------------ pieces
    def consequent_regressor(self, x: Tensor) -> Tensor:
        """``z̄(x) = [1, z_1(x), …, z_{m−1}(x)]``: ``(B, m)``."""
        one = torch.ones(x.shape[0], 1, dtype=x.dtype, device=x.device)
        if self.z_kind == "constant":
            return one
        if self.z_kind == "linear":
            return torch.cat([one, x[:, self.z_inputs]], dim=1)
        zz = self.z_fn(x)
        if zz.ndim != 2 or zz.shape != (x.shape[0], self.n_consequent - 1):
            raise ConfigError("network.z", f"returned shape {tuple(zz.shape)}, expected ({x.shape[0]}, "
                                           f"{self.n_consequent - 1})")
        return torch.cat([one, zz], dim=1)

    def features(self, x: Tensor) -> Tensor:
        """``ζ = ξ(x) ⊗ z̄(x)``: ``(B, n) -> (B, R·m)`` (rule-major: ``ζ[i·m + k] = ξ_i z̄_k``)."""
        if x.shape[-1] != self.n_inputs:
            raise ConfigError("network.n_inputs", f"network expects {self.n_inputs} inputs, got {tuple(x.shape)}")
        xi = self.premises.features(x[:, :self.premises.n_inputs])
        zb = self.consequent_regressor(x)
        return (xi.unsqueeze(2) * zb.unsqueeze(1)).reshape(x.shape[0], -1)

    def consequents(self, Theta: Tensor) -> Tensor:
        """The consequent matrix ``A_c``: ``Theta (B, R·m, p)`` or ``(R·m, p)`` -> ``(B|1, R, m, p)``."""
        if Theta.ndim == 2:
            Theta = Theta.unsqueeze(0)
        return Theta.reshape(Theta.shape[0], self.n_rules, self.n_consequent, -1)

    def rule_outputs(self, x: Tensor, Theta: Tensor) -> Tensor:
        """Rule consequents ``c_i(x) = a_{i,0} + Σ_k a_{i,k} z_k(x)``: ``(B, R, p)``."""
        A = self.consequents(Theta)
        zb = self.consequent_regressor(x)
        return torch.einsum("bk,brkp->brp", zb, A.expand(x.shape[0], -1, -1, -1))

    def describe(self) -> dict:
        d = {"type": "takagi_sugeno", "premises": self.premises.describe(), "z": self.z_kind,
             "n_consequent": self.n_consequent}
        return d


@register("network", "takagi_sugeno")
def takagi_sugeno(low=None, high=None, n=None, centres=None, membership: str = "gaussian", width=None,
                  inputs=None, z="linear", n_z=None, z_inputs=None, n_inputs=None) -> TakagiSugeno:
    """Takagi–Sugeno network with grid premises (``low``/``high``/``n`` or ``centres``) and consequents ``z``."""
    from .fuzzy import fuzzy_basis

    prem = fuzzy_basis(centres=centres, low=low, high=high, n=n, membership=membership, width=width, inputs=inputs,
                       n_inputs=n_inputs)
    return TakagiSugeno(prem, z=z, n_z=n_z, z_inputs=z_inputs, n_inputs=n_inputs)
