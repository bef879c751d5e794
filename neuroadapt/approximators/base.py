"""The approximator interface: a ``torch.nn.Module`` with ``features(x) -> (B, m)``.

A network whose output is linear in its adapted weights, ``u_ad = Θᵀ φ(x)``, only
has to say what ``φ`` is.  Every adaptive law of :mod:`neuroadapt.laws` then works
with it unchanged, because laws see features, never the network.

To add a network, subclass :class:`Approximator`, set ``n_inputs`` and ``n_features``
and implement :meth:`features`; refer to it in a config by import path
(``network: {type: "mypkg.nets:ChebyshevNet", ...}``).
"""
from __future__ import annotations

import torch
from torch import nn

Tensor = torch.Tensor


class Approximator(nn.Module):
    """Linear-in-the-weights function approximator ``Θᵀ φ(x)``.

    Attributes
    ----------
    n_inputs : int
        Size ``n`` of the input vector ``x``.
    n_features : int
        Number ``m`` of features; the adapted weight matrix is ``(m, p)``.
    """

    n_inputs: int = 0
    n_features: int = 0

    def features(self, x: Tensor) -> Tensor:
        """Feature vector ``φ(x)``: ``(B, n) -> (B, m)``."""
        raise NotImplementedError

    def check_features(self, dtype: torch.dtype = torch.float64) -> None:
        """Raise :class:`~neuroadapt.errors.BuildError` unless ``features`` of an ``(1, n_inputs)`` input is
        ``(1, n_features)``; called by the loop before a run."""
        from ..errors import BuildError

        if not self.n_inputs:
            return
        try:
            phi = self.features(torch.zeros(1, int(self.n_inputs), dtype=dtype))
        except Exception as exc:  # noqa: BLE001 - reported with the network's name
            raise BuildError(f"network ({type(self).__name__}): features() failed on a (1, {self.n_inputs}) input: "
                             f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None
        if tuple(phi.shape) != (1, int(self.n_features)):
            raise BuildError(f"network ({type(self).__name__}): features() returns shape {tuple(phi.shape)} for a "
                             f"(1, {self.n_inputs}) input but n_features = {self.n_features}")

    def forward(self, x: Tensor, Theta: Tensor) -> Tensor:
        """Network output ``Θᵀ φ(x)``: ``x (B, n)``, ``Theta (B, m, p) or (m, p)`` -> ``(B, p)``."""
        phi = self.features(x)
        if Theta.ndim == 2:
            return phi @ Theta
        return torch.einsum("bm,bmp->bp", phi, Theta)

    def weight_shape(self, n_outputs: int) -> tuple:
        """Shape ``(m, p)`` of the adapted weights for ``p`` outputs."""
        return (self.n_features, int(n_outputs))
