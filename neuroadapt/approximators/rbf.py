"""Gaussian radial basis function network and a known-regressor wrapper."""
from __future__ import annotations

from typing import Callable, Optional, Sequence, Union

import torch

from .._validate import as_tensor
from ..errors import ConfigError
from ..registry import register
from .base import Approximator


class GaussianRBF(Approximator):
    """Gaussian RBF features ``φ_i(x) = exp(−‖x − c_i‖² / (2 w_i²))`` (plus an optional bias 1).

    Parameters
    ----------
    centres : (M, n)
        Centres ``c_i``.
    width : float or (M,)
        Widths ``w_i`` (same units as ``x``).
    bias : bool
        Append a constant feature 1 (then ``n_features = M + 1``).

    See :meth:`grid` for centres on a regular grid.
    """

    def __init__(self, centres, width=1.0, bias: bool = True):
        super().__init__()
        c = as_tensor(centres, "network.centres")
        if c.ndim != 2:
            raise ConfigError("network.centres", f"expected an (M, n) array, got shape {tuple(c.shape)}")
        w = as_tensor(width, "network.width")
        if w.ndim == 0:
            w = w.expand(c.shape[0]).clone()
        if w.shape != (c.shape[0],):
            raise ConfigError("network.width", f"expected a scalar or {c.shape[0]} widths, got shape {tuple(w.shape)}")
        if (w <= 0).any():
            raise ConfigError("network.width", f"widths must be > 0, got {w.tolist()}")
        self.register_buffer("centres", c)
        self.register_buffer("inv2w2", 1.0 / (2.0 * w * w))
        self.bias = bool(bias)
        self.n_inputs = c.shape[1]
        self.n_features = c.shape[0] + int(self.bias)
        self._c2 = None

    @classmethod
    def grid(cls, low: Sequence[float], high: Sequence[float], n: Sequence[int] | int, width=1.0,
             bias: bool = True) -> "GaussianRBF":
        """Centres on the regular grid ``low..high`` with ``n`` points per input (``n`` int or per input)."""
        low = as_tensor(low, "network.low", ndim=1).tolist()
        high = as_tensor(high, "network.high", ndim=1).tolist()
        if len(low) != len(high):
            raise ConfigError("network.high", f"needs {len(low)} entries like 'low', got {len(high)}")
        if any(lo >= hi for lo, hi in zip(low, high)):
            raise ConfigError("network.low", f"must be below high in every input, got low {low} and high {high}")

        def count(v):
            return isinstance(v, int) and not isinstance(v, bool) and v >= 1

        ns = [n] * len(low) if not isinstance(n, (list, tuple)) else list(n)
        if len(ns) != len(low) or not all(count(v) for v in ns):
            raise ConfigError("network.n", f"expected a positive integer count (or one per input, {len(low)}), "
                                           f"got {n!r}")
        axes = [torch.linspace(lo, hi, k, dtype=torch.float64) for lo, hi, k in zip(low, high, ns)]
        mesh = torch.meshgrid(*axes, indexing="ij")
        centres = torch.stack([m.reshape(-1) for m in mesh], dim=1)
        return cls(centres, width, bias)

    def features(self, x):
        # ‖x − c‖² = ‖x‖² − 2 x·c + ‖c‖², one matmul for the whole batch
        c = self.centres.to(x.dtype)
        d2 = (x * x).sum(-1, keepdim=True) - 2.0 * x @ c.T + (c * c).sum(-1)
        phi = torch.exp(-d2.clamp_min(0.0) * self.inv2w2.to(x.dtype))
        if self.bias:
            phi = torch.cat([phi, torch.ones_like(phi[:, :1])], dim=1)
        return phi


@register("network", "known_regressor")
class KnownRegressor(Approximator):
    """Features given by a user function ``φ(x)`` (the structured, "known-regressor" case).

    Parameters
    ----------
    fn : callable
        ``(B, n) -> (B, m)``, written with torch operations.
    n_inputs, n_features : int
    """

    def __init__(self, fn: Callable[[torch.Tensor], torch.Tensor], n_inputs: int, n_features: int):
        super().__init__()
        if not callable(fn):
            raise ConfigError("network.fn", f"must be callable, got {fn!r}")
        self.fn = fn
        self.n_inputs = int(n_inputs)
        self.n_features = int(n_features)

    def features(self, x):
        phi = self.fn(x)
        if phi.ndim != 2 or phi.shape[1] != self.n_features:
            raise ConfigError("network.fn", f"returned shape {tuple(phi.shape)}, expected (B, {self.n_features})")
        return phi


@register("network", "plant_regressor")
class PlantRegressor(KnownRegressor):
    """The exact regressor of a :class:`~neuroadapt.plants.MatchedUncertaintyPlant` (ideal parametrisation)."""

    def __init__(self, plant):
        if not hasattr(plant, "regressor"):
            raise ConfigError("network.type", f"plant {type(plant).__name__} has no regressor() to reuse")
        k = plant.W_true.shape[-2]
        super().__init__(plant.regressor, plant.n_states, k)


@register("network", "rbf")
def rbf(centres: Optional[Sequence[Sequence[float]]] = None, low: Optional[Sequence[float]] = None,
        high: Optional[Sequence[float]] = None, n: Union[int, Sequence[int], None] = None, width=1.0,
        bias: bool = True) -> GaussianRBF:
    """Gaussian RBF network from explicit ``centres`` (M, n) or a grid ``low``/``high``/``n`` per input."""
    if centres is not None:
        if low is not None or high is not None or n is not None:
            raise ConfigError("network.centres", "give either centres or a grid (low, high, n), not both")
        return GaussianRBF(centres, width, bias)
    if low is None or high is None or n is None:
        raise ConfigError("network", "rbf needs 'centres' or all of 'low', 'high', 'n'")
    return GaussianRBF.grid(low, high, n, width, bias)
