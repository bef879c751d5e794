"""Square plants in input–output normal form.

A square plant with vector relative degree ``r = (r_1, …, r_p)`` (sheet eqs. 11.2–11.3)::

    Y^{(r)} = A(X) + B(X) U,        A (B, p),  B (B, p, p)

is written here in normal form: the state holds, for each output ``i``, the chain
``y_i, ẏ_i, …, y_i^{(r_i−1)}`` at the indices ``output_states[i]`` (and, for plants with zero
dynamics, further states driven by :meth:`NormalFormPlant.zero_dynamics`).  A controller of
:mod:`neuroadapt.controllers.direct_adaptive_fuzzy` reads ``relative_degree``,
``output_states``, :meth:`~NormalFormPlant.io_model` (for checks and the exact benchmark
only) and :meth:`~NormalFormPlant.b_d` (the known bound of assumption P3).

"""
from __future__ import annotations

from typing import List, Optional, Tuple

import torch

from .base import Plant

Tensor = torch.Tensor


class NormalFormPlant(Plant):
    """Base of square plants ``Y^{(r)} = A(X) + B(X) U`` whose state holds the output derivatives.

    Subclasses set ``relative_degree`` (list of ``r_i``), ``output_states`` (list of index lists,
    ``output_states[i][k]`` is the state entry holding ``y_i^{(k)}``, ``k < r_i``), ``n_states``
    and implement :meth:`io_model`.  :meth:`f` is then the chain of integrators closed by
    ``A + B U``; plants with extra (zero-dynamics) states override :meth:`zero_dynamics`.

    Attributes
    ----------
    relative_degree : list of int
    output_states : list of list of int
    """

    relative_degree: List[int] = []
    output_states: List[List[int]] = []

    def io_model(self, x: Tensor) -> Tuple[Tensor, Tensor]:
        """``(A(X), B(X))`` of eq. (11.3): ``(B, p)`` and ``(B, p, p)``."""
        raise NotImplementedError

    def b_d(self, x: Tensor) -> Tensor:
        """Known bound ``b_d(X) ≥ ‖d/dt B⁻¹(X)‖₂`` along solutions (assumption P3): ``(B,)``."""
        raise NotImplementedError(f"{type(self).__name__} declares no bound b_d(X) (assumption P3)")

    def zero_dynamics(self, t: Tensor, x: Tensor, u: Tensor) -> Optional[Tensor]:
        """Derivatives of the states not in any output chain, ``(B, n − Σ r_i)``; None when there are none."""
        return None

    def ideal_control(self, x: Tensor, nu: Tensor) -> Tensor:
        """Feedback-linearising control ``U* = B⁻¹(−A + ν)`` (eq. 11.4): ``(B, p)``."""
        A, Bm = self.io_model(x)
        return torch.linalg.solve(Bm, (nu - A).unsqueeze(-1)).squeeze(-1)

    def h(self, t, x):
        idx = self.__dict__.get("_h_idx")
        if idx is None:
            idx = self.__dict__["_h_idx"] = torch.tensor([ch[0] for ch in self.output_states])
        return x.index_select(1, idx)

    def f(self, t, x, u):
        A, Bm = self.io_model(x)
        top = A + torch.einsum("bij,bj->bi", Bm, u)
        dx = torch.zeros_like(x)
        for i, ch in enumerate(self.output_states):
            for k in range(len(ch) - 1):
                dx[:, ch[k]] = x[:, ch[k + 1]]
            dx[:, ch[-1]] = top[:, i]
        zd = self.zero_dynamics(t, x, u)
        if zd is not None:
            used = sorted(j for ch in self.output_states for j in ch)
            rest = [j for j in range(self.n_states) if j not in used]
            dx[:, rest] = zd
        return dx
