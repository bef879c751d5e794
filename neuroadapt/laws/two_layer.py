"""Tuning laws for a multilayer network adapted in all layers (Lewis, Yesildirek & Liu 1996).

For ``u_ad = Wᵀ σ̄(V_Lᵀ … σ̄(V_1ᵀ ζ̄))`` entering the control with a minus sign and an
error signal ``ρ`` (``(B, p)``; ``ρ = BᵀPe`` in MRAC, ``ρ = γ k_c ξ̂`` in
hoseini_farrokhi_nn_output_feedback.md eq. 34), the laws are, in neuroadapt's convention
``e = x − x_m`` (hoseini_farrokhi eq. 24; Lewis, Yesildirek & Liu 1996, Theorem 3.2)::

    dW/dt   = Γ_W [ (σ̄ − σ̄' ẑ) ρᵀ            − σ_W W   − μ_W ‖ρ‖ W   ]
    dV_l/dt = Γ_V [ ∂(ρᵀ u_ad)/∂V_l           − σ_V V_l − μ_V ‖ρ‖ V_l ]

``ẑ = V_Lᵀ ζ̄_L`` is the last hidden layer's pre-activation and ``σ̄'`` its Jacobian (zero for
the bias entry).  For one hidden layer ``∂(ρᵀu_ad)/∂V = ζ̄ (σ̂'ᵀ Ŵ ρ)ᵀ``, exactly eq. (24).
For two hidden layers the inner gradients are the chain rule through both σ' (the
first-order Taylor expansion of the ideal network about the estimate, the same step as
hoseini_farrokhi eq. 20–22, taken for every layer), and the outer term keeps the
``σ̄ − σ̄'ẑ`` correction (it comes from ``W*ᵀ = Ŵᵀ − W̃ᵀ`` multiplying ``σ̄'(ẑ* − ẑ)``
whatever the depth).

Lyapunov function (hoseini_farrokhi eq. 36, MRAC form)::

    L = eᵀPe + tr(W̃ᵀ Γ_W⁻¹ W̃) + Σ_l tr(Ṽ_lᵀ Γ_V⁻¹ Ṽ_l),   W̃ = Ŵ − W*, Ṽ = V̂ − V*

Along the linearised error dynamics ``de/dt = A_m e − B [W̃ᵀ(σ̄ − σ̄'ẑ) + Ŵᵀ σ̄' ∂ẑ/∂V · Ṽ]``
the gradient parts cancel every cross term, ``dL/dt = −eᵀQe − 2σ_W tr(W̃ᵀŴ) − …``; the
σ-modification (Ioannou; constant leakage, hoseini eq. 24 with ``k_w = σ_W``) or
e-modification (Narendra–Annaswamy; Lewis's ``κ ‖r‖`` term) makes the weights
uniformly ultimately bounded without persistent excitation.

The sign convention is that of :mod:`neuroadapt.laws.base`: a paper that writes
``e = x_m − x`` flips ``ρ``.
"""
from __future__ import annotations

from typing import Dict, Iterable, List, Mapping, Optional, Sequence

import torch

from .._validate import as_tensor, check_pd
from ..errors import BuildError, ConfigError
from .base import per_member

Tensor = torch.Tensor


class Gain:
    """An adaptation gain acting on the rows of a weight matrix: scalar, per member ``(B,)``,
    ``(k, k)`` or ``(B, k, k)`` (symmetric positive definite), as :class:`~neuroadapt.laws.AdaptiveLaw`'s Γ."""

    def __init__(self, value, field: str):
        G = as_tensor(value, field)
        self.field = field
        if G.ndim == 0:
            if G.item() <= 0:
                raise ConfigError(field, f"must be > 0, got {G.item()!r}")
            self.kind = "scalar"
        elif G.ndim == 1:
            if (G <= 0).any():
                raise ConfigError(field, f"per-member gains must be > 0, got {G.tolist()}")
            self.kind = "member"
        elif G.ndim in (2, 3):
            check_pd(G, field)
            self.kind = "matrix" if G.ndim == 2 else "member_matrix"
        else:
            raise ConfigError(field, f"expected a scalar, (B,), (k, k) or (B, k, k), got shape {tuple(G.shape)}")
        self.G = G

    def check_rows(self, k: int) -> None:
        if self.kind in ("matrix", "member_matrix") and self.G.shape[-1] != k:
            raise ConfigError(self.field, f"is {tuple(self.G.shape[-2:])} but the weight matrix has {k} rows")

    def apply(self, Y: Tensor) -> Tensor:
        """``Γ Y`` for ``Y`` ``(B, k, c)``."""
        G = self.G.to(Y.dtype)
        if self.kind == "scalar":
            return G * Y
        if self.kind == "member":
            return G.reshape(-1, 1, 1) * Y
        if self.kind == "matrix":
            return torch.matmul(G, Y)
        return torch.matmul(G, Y)

    def inverse_apply(self, Y: Tensor) -> Tensor:
        """``Γ⁻¹ Y`` (for Lyapunov functions in analysis and tests)."""
        G = self.G.to(Y.dtype)
        if self.kind == "scalar":
            return Y / G
        if self.kind == "member":
            return Y / G.reshape(-1, 1, 1)
        return torch.linalg.solve(G, Y)

    def tolist(self):
        return self.G.tolist()


class TwoLayerLaw:
    """All-layer tuning laws of Lewis, Yesildirek & Liu (1996) with σ- or e-modification.

    See the module docstring for the equations (hoseini_farrokhi_nn_output_feedback.md eq. 24).

    Parameters
    ----------
    Gamma_W : float, (B,), (m, m) or (B, m, m)
        Outer-layer gain ``Γ_W`` (Lewis's ``F``; Hoseini's ``γ_w``).
    Gamma_V : float, (B,), (a_1, a_1) or (B, a_1, a_1)
        Hidden-layer gain ``Γ_V`` (Lewis's ``G``; Hoseini's ``γ_V``) of the first hidden layer, and of
        the second unless ``Gamma_V2`` is given.
    sigma_W, sigma_V : float or (B,)
        σ-modification leakages (Hoseini's ``k_w``, ``k_V``); ``sigma_V`` defaults to ``sigma_W``.
    mu_W, mu_V : float or (B,)
        e-modification gains (Lewis's ``κ``), multiplying ``‖ρ‖``; ``mu_V`` defaults to ``mu_W``.
    correction : bool
        Keep the ``− σ̄' ẑ`` term in the outer law (True, as in the papers); False gives the plain
        backpropagation gradient for ``W`` too.
    rho : str
        Name of the error signal ``ρ`` in the controller's context.  ``"ePB"`` (default) is
        ``BᵀPe`` computed from ``e`` and the constants ``P``, ``B``; any other name is read as a
        ``(B, p)`` signal the controller provides (for example ``"rho"`` in Hoseini's scheme).
    Gamma_V2 : optional
        Gain of the second hidden layer's weights ``V_2`` (``(a_2, a_2)`` for a matrix).
    """

    def __init__(self, Gamma_W, Gamma_V, sigma_W=0.0, sigma_V=None, mu_W=0.0, mu_V=None,
                 correction: bool = True, rho: str = "ePB", Gamma_V2=None):
        self.Gamma_W = Gain(Gamma_W, "law.Gamma_W")
        self._Gamma_V_spec = [Gamma_V, Gamma_V if Gamma_V2 is None else Gamma_V2]
        self.Gamma_V: List[Gain] = [Gain(Gamma_V, "law.Gamma_V")]
        self.sigma_W = per_member(sigma_W, "law.sigma_W")
        self.sigma_V = self.sigma_W if sigma_V is None else per_member(sigma_V, "law.sigma_V")
        self.mu_W = per_member(mu_W, "law.mu_W")
        self.mu_V = self.mu_W if mu_V is None else per_member(mu_V, "law.mu_V")
        self.correction = bool(correction)
        self._leak_W = _nonzero(self.sigma_W) or _nonzero(self.mu_W)
        self._leak_V = _nonzero(self.sigma_V) or _nonzero(self.mu_V)
        if not isinstance(rho, str) or not rho:
            raise ConfigError("law.rho", f"expected a signal name, got {rho!r}")
        self.rho_name = rho
        self.const: Dict[str, Tensor] = {}
        self._bound = False
        #: Compatibility with controllers that ask an adaptive law for these.
        self.projection = None
        self.has_stiff = False

    # ---------------------------------------------------------------- binding
    @property
    def requires(self) -> set:
        return {"e", "P", "B"} if self.rho_name == "ePB" else {self.rho_name}

    def bind(self, const: Mapping[str, Tensor], signals: Iterable[str], layer_shapes: Sequence[tuple], m: int,
             p: int, owner: str = "controller") -> "TwoLayerLaw":
        """Check the context and the gains against the network; ``layer_shapes`` are the ``(a_l, h_l)``."""
        have = set(const) | set(signals)
        missing = sorted(r for r in self.requires if r not in have)
        if missing:
            raise BuildError(f"law (TwoLayerLaw, rho={self.rho_name!r}) needs {missing} but {owner} provides only "
                             f"{sorted(have)}")
        L = len(layer_shapes)
        if L not in (1, 2):
            raise ConfigError("network.hidden", f"TwoLayerLaw handles one or two hidden layers, got {L}")
        self.Gamma_V = [Gain(self._Gamma_V_spec[0], "law.Gamma_V")]
        if L == 2:
            self.Gamma_V.append(Gain(self._Gamma_V_spec[1], "law.Gamma_V2"))
        self.Gamma_W.check_rows(m)
        for g, (a, _h) in zip(self.Gamma_V, layer_shapes):
            g.check_rows(a)
        self.const = {k: torch.as_tensor(v, dtype=torch.float64) for k, v in const.items()}
        if self.rho_name == "ePB":
            self.const["PB"] = self.const["P"] @ self.const["B"]
        self.m, self.p, self.layer_shapes = m, p, list(layer_shapes)
        self._bound = True
        return self

    # ---------------------------------------------------------------- evaluation
    def rho(self, signals: Mapping[str, Tensor]) -> Tensor:
        """The error signal ``ρ`` ``(B, p)`` from the controller's signals."""
        if self.rho_name == "ePB":
            e = signals["e"]
            return e @ self.const["PB"].to(e.dtype)
        return signals[self.rho_name]

    def rates(self, network, cache, W: Tensor, rho: Tensor):
        """``(dW/dt, [dV_l/dt])``.

        Parameters
        ----------
        network : MLP-like
            Provides ``linearized_features(cache)`` and ``backprop(cache, W, rho)``.
        cache : HiddenCache
            The hidden layers evaluated at the current input with ``derivative=True``.
        W : (B, m, p)
        rho : (B, p)
        """
        if not self._bound:
            raise BuildError("TwoLayerLaw used before bind(); the controller must bind it when the loop is built")
        phi_W = cache.phi
        if self.correction:
            phi_W = phi_W - network.linearized_features(cache)
        yW = phi_W.unsqueeze(2) * rho.unsqueeze(1)
        grads = network.backprop(cache, W, rho)
        nrho = torch.linalg.vector_norm(rho, dim=1).reshape(-1, 1, 1)
        dt = W.dtype
        leakW = self.sigma_W.to(dt) + self.mu_W.to(dt) * nrho
        leakV = self.sigma_V.to(dt) + self.mu_V.to(dt) * nrho
        if self._leak_W:
            yW = yW - leakW * W
        dW = self.Gamma_W.apply(yW)
        dVs = []
        for g, G, V in zip(grads, self.Gamma_V, cache.weights):
            y = g - leakV * V if self._leak_V else g
            dVs.append(G.apply(y))
        return dW, dVs

    def lyapunov(self, e: Tensor, P: Tensor, W_tilde: Tensor, V_tilde: Sequence[Tensor]) -> Tensor:
        """``L = eᵀPe + tr(W̃ᵀΓ_W⁻¹W̃) + Σ tr(Ṽ_lᵀΓ_V⁻¹Ṽ_l)`` per member, ``(B,)``."""
        L = torch.einsum("bi,ij,bj->b", e, P.to(e.dtype), e)
        L = L + (W_tilde * self.Gamma_W.inverse_apply(W_tilde)).sum((1, 2))
        for G, Vt in zip(self.Gamma_V, V_tilde):
            L = L + (Vt * G.inverse_apply(Vt)).sum((1, 2))
        return L

    def describe(self) -> dict:
        return {"type": "two_layer", "Gamma_W": self.Gamma_W.tolist(), "Gamma_V": [g.tolist() for g in self.Gamma_V],
                "sigma_W": self.sigma_W.reshape(-1).tolist(), "sigma_V": self.sigma_V.reshape(-1).tolist(),
                "mu_W": self.mu_W.reshape(-1).tolist(), "mu_V": self.mu_V.reshape(-1).tolist(),
                "correction": self.correction, "rho": self.rho_name}


def _nonzero(v: Tensor) -> bool:
    return bool((v != 0).any())
