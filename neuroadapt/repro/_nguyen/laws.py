"""A law whose stiff terms are integrated exactly for selected batch members only.

:class:`~neuroadapt.laws.AdaptiveLaw` switches its exact (exponential-Euler) update of the
terms along ``ΓΦ`` on or off for the whole batch.  A batched sweep that mixes standard MRAC
(whose sampled-data behaviour under RK4 is part of what is measured) with OCM at very large
``Γ`` (whose damping rate ``λ = ν ΦᵀΓΦ |BᵀPA_c⁻¹B|`` gives ``λΔt`` far above RK4's limit
2.78) needs the choice per member: :class:`MemberExactLaw` integrates the members with
``exact_mask[b] = True`` exactly (nguyen_ocm.md §2.5) and the others with the loop's explicit
integrator.
"""
from __future__ import annotations

from typing import Iterable, Optional

import numpy as np
import torch

from ...errors import ConfigError
from ...laws.base import AdaptiveLaw, DeadZone, LawTerm, Projection


class MemberExactLaw(AdaptiveLaw):
    """:class:`~neuroadapt.laws.AdaptiveLaw` with a per-member choice of the exact update.

    Parameters
    ----------
    Gamma, terms, projection, dead_zone
        As for :class:`~neuroadapt.laws.AdaptiveLaw`.
    exact_mask : (B,) bool
        Members whose terms along ``ΓΦ`` are integrated by :meth:`exact_update`; the others use
        the explicit integrator for every term.
    """

    def __init__(self, Gamma, terms: Iterable[LawTerm], exact_mask, projection: Optional[Projection] = None,
                 dead_zone: Optional[DeadZone] = None):
        super().__init__(Gamma, terms, projection, dead_zone, exact=True)
        m = torch.as_tensor(np.asarray(exact_mask, dtype=bool)).reshape(-1)
        if m.numel() == 0:
            raise ConfigError("law.exact_mask", "needs one flag per batch member")
        self.mask = m
        self._m3 = m.reshape(-1, 1, 1)
        self.all_exact = bool(m.all())
        self.none_exact = not bool(m.any())

    def bind(self, const, signals, m, p, owner="controller"):
        super().bind(const, signals, m, p, owner)
        # the damping matrix N of the terms along ΓΦ is constant (ν and BᵀPA_c⁻¹B are fixed at build time), so
        # whether it is diagonal is decided once here and the update has no branch on tensor values
        N = self._damping(p, torch.float64, "cpu")
        off = (N - torch.diag_embed(torch.diagonal(N, dim1=-2, dim2=-1))).abs().max().item()
        self._diag_N = p == 1 or off <= 1e-13 * max(1.0, N.abs().max().item())
        return self

    def rate(self, Theta, Phi, signals):
        """Explicit part of ``dΘ/dt``: every term for the explicit members, the terms not along ``ΓΦ`` for the
        exact ones (one pass over the terms)."""
        ctx = self.context(signals)
        y = torch.zeros_like(Theta)
        for t in self.terms:
            v = t(Theta, Phi, ctx)
            if t.phi_direction:
                if self.all_exact:
                    continue
                if not self.none_exact:
                    v = torch.where(self._m3, torch.zeros_like(v), v)
            y = y + v
        r = self.gamma_apply(y)
        if self.dead_zone is not None:
            r = self.dead_zone(ctx) * r
        if self.projection is not None:
            r = self.projection(Theta, r, self.gamma_apply)
        return r

    @property
    def has_stiff(self) -> bool:
        return True

    def exact_update(self, Theta, Phi, signals, dt):
        """Exact (exponential-Euler) update of the terms along ``ΓΦ`` for the masked members, ``e`` and ``Φ``
        frozen over the step (nguyen_ocm.md §2.5): with ``w = ΦᵀΘ``, ``s = ΦᵀΓΦ`` and the terms written
        ``Φ (c + w N)``, ``ΔΘ = ΓΦ · (c + wN) Δt φ₁(s N Δt)``, ``φ₁(Z) = Z⁻¹(e^Z − I)`` (elementwise when ``N``
        is diagonal, by a block matrix exponential otherwise).  Then the projection's ``post_step``."""
        if self.none_exact:
            return self.post_step(Theta)
        B, m, p = Theta.shape
        ctx = self.context(signals)
        c = torch.zeros(B, p, dtype=Theta.dtype, device=Theta.device)
        N = torch.zeros(1, p, p, dtype=Theta.dtype, device=Theta.device)
        for t in self.terms:
            if t.phi_direction:
                ci, Ni = t.phi_row(ctx, p)
                if ci is not None:
                    c = c + ci
                if Ni is not None:
                    N = N + (Ni if Ni.ndim == 3 else Ni.unsqueeze(0)).to(Theta.dtype)
        GPhi = self.gamma_apply(Phi.unsqueeze(2)).squeeze(2)  # (B, m)
        s = (Phi * GPhi).sum(1)
        dz = self.dead_zone(ctx).reshape(-1) if self.dead_zone is not None else None
        s_eff = s if dz is None else s * dz
        w = torch.bmm(Phi.unsqueeze(1), Theta).squeeze(1)  # (B, p)
        n = torch.diagonal(N, dim1=-2, dim2=-1)  # (1|B, p)
        if self._diag_N:
            rowrate = c + w * n
            z = s_eff.unsqueeze(1) * n * dt
            small = z.abs() < 1e-8
            phi1 = torch.where(small, 1.0 + 0.5 * z, torch.expm1(z) / torch.where(small, torch.ones_like(z), z))
            inc = rowrate * (dt * phi1)
        else:
            rowrate = c + torch.bmm(w.unsqueeze(1), N.expand(B, p, p)).squeeze(1)
            Z = s_eff.reshape(-1, 1, 1) * N * dt
            eye = torch.eye(p, dtype=Theta.dtype, device=Theta.device).expand(B, p, p)
            top = torch.cat([Z.expand(B, p, p), eye], dim=2)
            aug = torch.cat([top, torch.zeros_like(top)], dim=1)
            phi1 = torch.linalg.matrix_exp(aug)[:, :p, p:]
            inc = dt * torch.bmm(rowrate.unsqueeze(1), phi1).squeeze(1)
        if dz is not None:
            inc = inc * dz.unsqueeze(1)
        new = self.post_step(Theta + GPhi.unsqueeze(2) * inc.unsqueeze(1))
        if self.all_exact:
            return new
        return torch.where(self._m3, new, self.post_step(Theta))

    def describe(self):
        d = super().describe()
        d["exact_mask"] = self.mask.tolist()
        return d
