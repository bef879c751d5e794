"""Concurrent learning: the gradient law plus a term driven by a stack of recorded data.

Chowdhary & Johnson, "Concurrent learning for convergence in adaptive control without
persistency of excitation", CDC 2010, eq. (10); the singular-value-maximising stack of
Chowdhary & Johnson, ACC 2011, Algorithm 1.

With a history stack of ``s`` recorded pairs ``(φ_j, Δ_j)`` — features and the model error
``Δ_j`` they produced — the law adds, in neuroadapt's convention (``u = … − Θᵀφ``)::

    y_CL = −Σ_j φ_j ε_jᵀ,   ε_j = Θᵀφ_j − Δ_j                                    (eq. 10)

For an exact parametrisation ``Δ_j = Θ*ᵀφ_j``, ``ε_j = Θ̃ᵀφ_j`` and the term adds
``−2 Σ_j ‖Θ̃ᵀφ_j‖²`` to ``dV/dt`` (``V = eᵀPe + tr(Θ̃ᵀΓ⁻¹Θ̃)``): once the recorded ``φ_j``
span the feature space (``σ_min(Z) > 0``, ``Z = [φ_1 … φ_s]ᵀ``) Θ̂ converges to Θ*
exponentially, at the rate ``Γ σ_min(Z)²``, without persistent excitation.

The stack itself is state of the loop, kept by the controller
(:class:`~neuroadapt.controllers.ConcurrentLearningMRAC`); :func:`select_slot` is its recording
rule.
"""
from __future__ import annotations

from typing import Tuple

import torch

from ..registry import register
from .base import LawTerm, per_member

Tensor = torch.Tensor


@register("law_term", "concurrent_learning")
class ConcurrentLearning(LawTerm):
    """Concurrent-learning term ``y = −w Σ_j m_j φ_j (φ_jᵀΘ − Δ_jᵀ)`` (Chowdhary & Johnson 2010, eq. 10).

    Parameters
    ----------
    weight : float or (B,)
        Weight ``w ≥ 0`` of the recorded data against the instantaneous gradient (``Γ_c = w Γ``);
        ``w = 0`` is the gradient law alone (useful as a per-member comparison in one batch).

    Context (signals of the controller): ``cl_Phi`` (B, s, m) recorded features, ``cl_Delta``
    (B, s, p) recorded model errors, ``cl_mask`` (B, s) 1 for filled slots.
    Shapes: Theta (B, m, p) → (B, m, p).
    """

    type_name = "concurrent_learning"
    requires = ("cl_Phi", "cl_Delta", "cl_mask")

    def __init__(self, weight=1.0):
        self.weight = per_member(weight, "law.terms.weight")

    def __call__(self, Theta, Phi, ctx):
        Z, D, mask = ctx["cl_Phi"], ctx["cl_Delta"], ctx["cl_mask"]
        eps = torch.einsum("bsm,bmp->bsp", Z, Theta) - D  # ε_j = Θᵀφ_j − Δ_j
        y = torch.einsum("bsm,bsp->bmp", Z * mask.unsqueeze(2), eps)
        return -self.weight.to(Theta.dtype) * y

    def describe(self):
        return {"type": "concurrent_learning", "weight": self.weight.reshape(-1).tolist()}


def gram(Z: Tensor, mask: Tensor) -> Tensor:
    """``ZᵀZ`` over the filled slots: ``Z (B, s, m)``, ``mask (B, s)`` → ``(B, m, m)``."""
    Zm = Z * mask.unsqueeze(2)
    return Zm.transpose(1, 2) @ Zm


def select_slot(Z: Tensor, mask: Tensor, phi: Tensor) -> Tuple[Tensor, Tensor, Tensor]:
    """Where a new point ``φ`` goes in the stack, by the singular-value-maximising rule.

    Chowdhary & Johnson (ACC 2011), Algorithm 1: while the stack has an empty slot the point
    takes the first one; once it is full, the point replaces the slot ``j`` whose replacement
    gives the largest ``σ_min`` of the stack, and only if that exceeds the current ``σ_min``.
    ``σ_min(Z)² = λ_min(ZᵀZ)``; replacing slot ``j`` changes the Gram matrix by the rank-two
    update ``− z_j z_jᵀ + φφᵀ``, so the ``s`` candidates cost ``s`` small symmetric eigenvalue
    problems, batched.  No branching on tensor values (the compiled engine traces it).

    Parameters
    ----------
    Z : (B, s, m)
        Recorded features.
    mask : (B, s)
        1 where a slot is filled (slots fill in order).
    phi : (B, m)
        Candidate point.

    Returns
    -------
    slot : (B,) int64
        Slot the point would take.
    better : (B,) bool
        True when taking it is accepted (an empty slot, or a replacement that raises ``σ_min``).
    sigma_min : (B,)
        ``σ_min`` of the current stack (0 while it has fewer points than features).
    """
    B, s, m = Z.shape
    G = gram(Z, mask)
    lam_cur = torch.linalg.eigvalsh(G)[:, 0]
    n_fill = mask.sum(1)
    full = n_fill >= s
    zz = Z.unsqueeze(3) * Z.unsqueeze(2)  # (B, s, m, m): z_j z_jᵀ
    pp = (phi.unsqueeze(2) * phi.unsqueeze(1)).unsqueeze(1)
    lam_j = torch.linalg.eigvalsh(G.unsqueeze(1) - zz + pp)[..., 0]  # (B, s)
    best = torch.argmax(lam_j, dim=1)
    lam_best = torch.gather(lam_j, 1, best.unsqueeze(1)).squeeze(1)
    first_empty = torch.clamp(n_fill.to(torch.int64), max=s - 1)
    slot = torch.where(full, best, first_empty)
    better = torch.where(full, lam_best > lam_cur, torch.ones_like(full))
    return slot, better, torch.sqrt(torch.clamp(lam_cur, min=0.0))
