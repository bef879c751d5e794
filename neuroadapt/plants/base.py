"""Plant base class: ``dx/dt = f(t, x, u)``, output ``y = h(t, x)``."""
from __future__ import annotations

from typing import Dict, Optional, Tuple

import torch

from .._validate import as_tensor
from ..errors import ConfigError
from ..sim.block import Block, StateDecl

Tensor = torch.Tensor


class Plant(Block):
    """A plant of the loop.

    Subclasses set ``n_states``, ``n_inputs`` (and ``n_outputs`` if ``h`` is not the identity)
    and implement :meth:`f`.  Parameters that differ per batch member are stored with a
    leading dimension of size ``B`` (or 1 to share them).

    Parameters
    ----------
    x0 : array, shape (n,) or (B, n)
        Initial state.

    Notes
    -----
    True parameters (what the simulation uses) are the constructor arguments; the
    *nominal* model a controller may use for design is :meth:`nominal_linear_model`,
    by default the Jacobian linearisation at the origin with the true parameters.
    """

    n_states: int = 0
    n_inputs: int = 1
    n_outputs: Optional[int] = None

    def __init__(self, x0=None):
        super().__init__()
        if x0 is None:
            x0 = [0.0] * self.n_states
        x0 = as_tensor(x0, "plant.x0")
        if x0.ndim not in (1, 2) or x0.shape[-1] != self.n_states:
            raise ConfigError("plant.x0", f"expected {self.n_states} entries (or a (B, {self.n_states}) array), "
                                          f"got shape {tuple(x0.shape)}")
        self.register_buffer("x0", x0)

    # -- model -------------------------------------------------------------
    def f(self, t: Tensor, x: Tensor, u: Tensor) -> Tensor:
        """State derivative, ``(B, n)`` from ``x`` ``(B, n)`` and ``u`` ``(B, m)``."""
        raise NotImplementedError

    def h(self, t: Tensor, x: Tensor) -> Tensor:
        """Measured output ``(B, q)``; the full state by default."""
        return x

    def measure(self, t: Tensor, x: Tensor, u: Tensor) -> Tensor:
        """Output ``(B, q)`` when the input ``u`` ``(B, m)`` is known too; ``h(t, x)`` unless the
        plant has a direct feedthrough (:class:`~neuroadapt.plants.LinearPlant` with ``D ≠ 0``)."""
        return self.h(t, x)

    # -- block interface ---------------------------------------------------
    def state_decl(self):
        return {"x": StateDecl((self.n_states,))}

    def initial_state(self, batch, dtype, device):
        return {"x": self.x0.to(dtype=dtype, device=device)}

    reads = ()
    writes = ("x", "y")

    def output(self, t, s, sig):
        x = s["x"]
        return {"x": x, "y": self.h(t, x)}

    def derivative(self, t, s, sig):
        return {"x": self.f(t, s["x"], sig["u_plant"])}

    # -- analysis ----------------------------------------------------------
    def linearize(self, x0=None, u0=None, t: float = 0.0) -> Tuple[Tensor, Tensor]:
        """Jacobians ``A = ∂f/∂x`` and ``B = ∂f/∂u`` at ``(x0, u0)`` (torch.func.jacrev).

        Returns
        -------
        A : Tensor (n, n)
        B : Tensor (n, m)
        """
        dtype = self.x0.dtype
        x0 = torch.zeros(self.n_states, dtype=dtype) if x0 is None else torch.as_tensor(x0, dtype=dtype)
        u0 = torch.zeros(self.n_inputs, dtype=dtype) if u0 is None else torch.as_tensor(u0, dtype=dtype)
        tt = torch.as_tensor(t, dtype=dtype)

        def fx(x, u):
            return self.f(tt, x.unsqueeze(0), u.unsqueeze(0))[0]

        A, Bm = torch.func.jacrev(fx, argnums=(0, 1))(x0, u0)
        return A.detach(), Bm.detach()

    def nominal_linear_model(self) -> Tuple[Tensor, Tensor]:
        """``(A, B)`` a controller designs with; override when the plant has a known nominal part."""
        return self.linearize()

    def describe(self) -> Dict[str, object]:
        """Parameters as plain Python values (for the resolved config and ``neuroadapt list``)."""
        return {k: v.tolist() for k, v in self.named_buffers()}


class MatchedUncertaintyPlant(Plant):
    """``dx/dt = A x + B (u + Δ(x))`` with ``Δ(x) = W*ᵀ β(x)`` (Nguyen 2008 eq. 1, wing rock, …).

    Parameters
    ----------
    A : (n, n), B : (n, m)
        Known nominal matrices.
    W_true : (k, m) or (B, k, m) or (k,) for m = 1
        True weights of the matched uncertainty over the regressor :meth:`regressor`.
    x0 : (n,) or (B, n)

    Subclasses implement :meth:`regressor` ``β(x) -> (B, k)``; the same function serves as
    the exact regressor of an ideal adaptive controller.
    """

    def __init__(self, A, B, W_true, x0=None):
        A = as_tensor(A, "plant.A", ndim=2)
        Bm = as_tensor(B, "plant.B")
        if Bm.ndim == 1:
            Bm = Bm.reshape(-1, 1)
        self.n_states = A.shape[0]
        self.n_inputs = Bm.shape[1]
        if A.shape != (self.n_states, self.n_states):
            raise ConfigError("plant.A", f"must be square, got shape {tuple(A.shape)}")
        if Bm.shape[0] != self.n_states:
            raise ConfigError("plant.B", f"expected {self.n_states} rows, got shape {tuple(Bm.shape)}")
        super().__init__(x0)
        W = as_tensor(W_true, "plant.W_true")
        if W.ndim == 1:
            W = W.reshape(-1, 1)
        if W.shape[-1] != self.n_inputs:
            raise ConfigError("plant.W_true", f"last dimension must be the input count {self.n_inputs}, "
                                              f"got shape {tuple(W.shape)}")
        self.register_buffer("A", A)
        self.register_buffer("B", Bm)
        self.register_buffer("W_true", W)

    def regressor(self, x: Tensor) -> Tensor:
        raise NotImplementedError

    def delta(self, x: Tensor) -> Tensor:
        """Matched uncertainty ``Δ(x) = W*ᵀ β(x)``, ``(B, m)``."""
        beta = self.regressor(x)
        if self.W_true.ndim == 2:
            return beta @ self.W_true
        return torch.einsum("bk,bkm->bm", beta, self.W_true)

    def f(self, t, x, u):
        return x @ self.A.T + (u + self.delta(x)) @ self.B.T

    def nominal_linear_model(self):
        return self.A.clone(), self.B.clone()
