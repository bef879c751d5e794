"""Features straight from the states: ``φ(x) = x`` or ``[x, 1]``.

The "plant states" feature option of an MRAC design: an uncertainty linear in the state
(``Δ(x) = Θ*ᵀ x``, or affine with a bias) needs no basis-function grid.
"""
from __future__ import annotations

from typing import Optional

import torch

from ..errors import ConfigError
from ..registry import register
from .base import Approximator


@register("network", "states")
class StateFeatures(Approximator):
    """``φ(x) = x`` (``bias=False``) or ``φ(x) = [x, 1]`` (``bias=True``).

    Parameters
    ----------
    plant : Plant, optional
        Injected by the config; its ``n_states`` sets the input size.
    n_inputs : int, optional
        State size when no plant is given.
    bias : bool
        Append the constant feature 1.

    Shapes: ``x (B, n) -> φ (B, n + bias)``.
    """

    def __init__(self, plant=None, n_inputs: Optional[int] = None, bias: bool = False):
        super().__init__()
        n = getattr(plant, "n_states", None) if n_inputs is None else n_inputs
        if n is None or isinstance(n, bool) or int(n) != n or int(n) < 1:
            raise ConfigError("network.n_inputs", f"needs a positive state size (or a plant), got {n!r}")
        self.n_inputs = int(n)
        self.bias = bool(bias)
        self.n_features = self.n_inputs + int(self.bias)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        if not self.bias:
            return x
        return torch.cat([x, torch.ones_like(x[:, :1])], dim=1)
