"""Fuzzy basis function network: memberships on a grid per input, product t-norm, normalised firing.

A fuzzy system with singleton fuzzification, product inference and centre-average
defuzzification (Wang & Mendel 1992; ordonez_passino_mimo_fuzzy.md §2.1 with ``m = 1``)::

    f(x) = Σ_i θ_i μ_i(x) / Σ_i μ_i(x) = θᵀ ξ(x),     μ_i(x) = Π_j μ_{j, k_j(i)}(x_j)

is linear in the rule consequent centres ``θ``: its features are the normalised firing
strengths ``ξ_i = μ_i / Σ μ``, which sum to one (a partition of unity).  Every law of
:mod:`neuroadapt.laws` adapts ``θ`` unchanged.

Rules are every combination of one membership function per input (a grid); rule ``i``
enumerates the combinations with the first input varying slowest (``meshgrid(indexing="ij")``,
the order of :meth:`GaussianRBF.grid <neuroadapt.approximators.GaussianRBF.grid>`).
"""
from __future__ import annotations

from typing import List, Optional, Sequence, Union

import torch

from .._validate import as_tensor
from ..errors import ConfigError
from ..registry import register
from .base import Approximator

Tensor = torch.Tensor

MEMBERSHIPS = ("gaussian", "triangular")


class FuzzyBasis(Approximator):
    """Normalised firing strengths of a grid of fuzzy rules, ``ξ(x)`` ``(B, R)``.

    Parameters
    ----------
    centres : sequence of 1-D arrays
        Membership centres per premise input (``K_j`` each, strictly increasing for triangular
        memberships).  ``R = Π_j K_j`` rules.
    membership : {"gaussian", "triangular"}
        ``gaussian``: ``μ(x) = exp(−½ ((x − c)/w)²)``; ``triangular``: the hat functions of the
        grid, with shoulders (``μ = 1`` beyond the outermost centres), so that the memberships of
        each input already sum to one.
    width : float or sequence, optional
        Gaussian widths ``w`` per input (scalar for all); default: the spacing of the centres.
    inputs : sequence of int, optional
        Indices of the premise variables in ``x`` (all of ``x`` by default).
    n_inputs : int, optional
        Size of ``x`` when ``inputs`` selects a subset (default ``max(inputs) + 1``).

    Notes
    -----
    Gaussian firing strengths are normalised in the log domain (``softmax`` of the summed
    log-memberships), so ``ξ`` stays finite and sums to one even far outside the grid, where
    every ``μ_i`` underflows.
    """

    def __init__(self, centres: Sequence, membership: str = "gaussian", width=None,
                 inputs: Optional[Sequence[int]] = None, n_inputs: Optional[int] = None):
        super().__init__()
        if membership not in MEMBERSHIPS:
            raise ConfigError("network.membership", f"must be one of {MEMBERSHIPS}, got {membership!r}")
        self.membership = membership
        cs: List[Tensor] = []
        for j, c in enumerate(centres):
            c = as_tensor(c, f"network.centres[{j}]").reshape(-1)
            if c.numel() < 1:
                raise ConfigError(f"network.centres[{j}]", "needs at least one centre")
            if c.numel() > 1 and not bool((c[1:] > c[:-1]).all()):
                raise ConfigError(f"network.centres[{j}]", f"centres must be strictly increasing, got {c.tolist()}")
            cs.append(c)
        if not cs:
            raise ConfigError("network.centres", "needs the centres of at least one input")
        d = len(cs)
        if inputs is None:
            idx = list(range(d))
        else:
            idx = [int(i) for i in inputs]
            if len(idx) != d:
                raise ConfigError("network.inputs", f"{len(idx)} indices for {d} premise inputs")
        if any(i < 0 for i in idx):
            raise ConfigError("network.inputs", f"indices must be >= 0, got {idx}")
        self.inputs = idx
        self.n_inputs = int(n_inputs) if n_inputs is not None else max(idx) + 1
        if self.n_inputs <= max(idx):
            raise ConfigError("network.n_inputs", f"is {self.n_inputs} but inputs index {max(idx)}")
        if width is None:
            ws = [(c[1:] - c[:-1]).mean() if c.numel() > 1 else torch.tensor(1.0, dtype=torch.float64) for c in cs]
        else:
            w = as_tensor(width, "network.width").reshape(-1)
            if w.numel() == 1:
                w = w.expand(d)
            if w.numel() != d:
                raise ConfigError("network.width", f"expected a scalar or {d} widths, got {w.tolist()}")
            if (w <= 0).any():
                raise ConfigError("network.width", f"widths must be > 0, got {w.tolist()}")
            ws = list(w)
        for j, (c, w) in enumerate(zip(cs, ws)):
            self.register_buffer(f"c_{j}", c.clone())
            self.register_buffer(f"w_{j}", torch.as_tensor(w, dtype=torch.float64).reshape(()))
        self.n_premises = d
        self.sizes = [c.numel() for c in cs]
        n = 1
        for k in self.sizes:
            n *= k
        self.n_rules = n
        self.n_features = n

    @classmethod
    def grid(cls, low: Sequence[float], high: Sequence[float], n: Union[int, Sequence[int]],
             membership: str = "gaussian", width=None, inputs=None, n_inputs=None) -> "FuzzyBasis":
        """Evenly spaced centres ``low..high`` with ``n`` memberships per input."""
        low = [float(v) for v in low]
        high = [float(v) for v in high]
        if len(low) != len(high):
            raise ConfigError("network.high", f"needs {len(low)} entries like 'low', got {len(high)}")
        ns = [int(n)] * len(low) if isinstance(n, (int, float)) else [int(v) for v in n]
        if len(ns) != len(low) or any(v < 1 for v in ns):
            raise ConfigError("network.n", f"expected a positive count per input ({len(low)}), got {n!r}")
        for j, (lo, hi, k) in enumerate(zip(low, high, ns)):
            if k > 1 and not hi > lo:
                raise ConfigError("network.high", f"high[{j}] = {hi} must exceed low[{j}] = {lo}")
        centres = [torch.linspace(lo, hi, k, dtype=torch.float64) for lo, hi, k in zip(low, high, ns)]
        return cls(centres, membership, width, inputs, n_inputs)

    # ------------------------------------------------------------------ memberships
    def centres(self, j: int) -> Tensor:
        return getattr(self, f"c_{j}")

    def memberships(self, x: Tensor) -> List[Tensor]:
        """Membership grades per premise input: list of ``(B, K_j)``."""
        out = []
        for j, i in enumerate(self.inputs):
            xj = x[:, i:i + 1]
            c = self.centres(j).to(x.dtype)
            if self.membership == "gaussian":
                w = getattr(self, f"w_{j}").to(x.dtype)
                out.append(torch.exp(-0.5 * ((xj - c) / w) ** 2))
            else:
                out.append(_triangular(xj, c))
        return out

    def firing(self, x: Tensor) -> Tensor:
        """Un-normalised firing strengths ``μ_i(x) = Π_j μ_{j,k_j}(x_j)`` (product t-norm): ``(B, R)``."""
        mus = self.memberships(x)
        B = x.shape[0]
        f = mus[0]
        for mu in mus[1:]:
            f = (f.unsqueeze(-1) * mu.unsqueeze(1)).reshape(B, -1)
        return f

    def features(self, x: Tensor) -> Tensor:
        """Normalised firing strengths ``ξ = μ / Σ μ``: ``(B, n) -> (B, R)``; rows sum to one."""
        if x.shape[-1] != self.n_inputs:
            raise ConfigError("network.n_inputs", f"network expects {self.n_inputs} inputs, got {tuple(x.shape)}")
        if self.membership == "gaussian":
            B = x.shape[0]
            logf = None
            for j, i in enumerate(self.inputs):
                c = self.centres(j).to(x.dtype)
                w = getattr(self, f"w_{j}").to(x.dtype)
                lj = -0.5 * ((x[:, i:i + 1] - c) / w) ** 2
                logf = lj if logf is None else (logf.unsqueeze(-1) + lj.unsqueeze(1)).reshape(B, -1)
            # softmax written out: torch.softmax on tiny tensors pays for its thread pool (ms on a busy machine)
            ef = torch.exp(logf - logf.amax(1, keepdim=True))
            return ef / ef.sum(1, keepdim=True)
        f = self.firing(x)
        return f / f.sum(1, keepdim=True)

    def rule_centres(self) -> Tensor:
        """Premise centre of every rule, ``(R, d)`` (rule order of :meth:`features`)."""
        axes = [self.centres(j) for j in range(self.n_premises)]
        mesh = torch.meshgrid(*axes, indexing="ij")
        return torch.stack([m.reshape(-1) for m in mesh], dim=1)

    def defuzzify(self, x: Tensor, Theta: Tensor) -> Tensor:
        """Centre-average defuzzification ``Σ θ_i μ_i / Σ μ_i`` (the same as ``forward``): ``(B, p)``."""
        return self.forward(x, Theta)

    def describe(self) -> dict:
        return {"type": "fuzzy_basis", "membership": self.membership,
                "centres": [self.centres(j).tolist() for j in range(self.n_premises)], "inputs": self.inputs}


def _triangular(x: Tensor, c: Tensor) -> Tensor:
    """Hat functions on the sorted centres ``c`` (K,), with shoulders; ``x`` (B, 1) -> (B, K)."""
    K = c.numel()
    if K == 1:
        return torch.ones(x.shape[0], 1, dtype=x.dtype, device=x.device)
    inf = torch.full((1,), float("inf"), dtype=c.dtype, device=c.device)
    c_prev = torch.cat([-inf, c[:-1]])
    c_next = torch.cat([c[1:], inf])
    left = torch.where(torch.isinf(c_prev), torch.ones_like(x),
                       (x - c_prev) / torch.where(torch.isinf(c_prev), torch.ones_like(c), c - c_prev))
    right = torch.where(torch.isinf(c_next), torch.ones_like(x),
                        (c_next - x) / torch.where(torch.isinf(c_next), torch.ones_like(c), c_next - c))
    return torch.minimum(left, right).clamp(0.0, 1.0)


@register("network", "fuzzy_basis")
def fuzzy_basis(centres=None, low=None, high=None, n=None, membership: str = "gaussian", width=None, inputs=None,
                n_inputs=None) -> FuzzyBasis:
    """Fuzzy basis network from explicit ``centres`` (one list per input) or a grid ``low``/``high``/``n``."""
    if centres is not None:
        if low is not None or high is not None or n is not None:
            raise ConfigError("network.centres", "give either centres or a grid (low, high, n), not both")
        return FuzzyBasis(centres, membership, width, inputs, n_inputs)
    if low is None or high is None or n is None:
        raise ConfigError("network", "fuzzy_basis needs 'centres' or all of 'low', 'high', 'n'")
    return FuzzyBasis.grid(low, high, n, membership, width, inputs, n_inputs)
