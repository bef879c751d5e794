"""Adaptive laws as composable terms.

A law computes the rate of the adapted weights ``Θ`` (shape ``(B, m, p)``) from the
features ``Φ`` (``(B, m)``) and a *context* the controller provides::

    dΘ/dt = Proj( dz(e) · Γ · Σ_k term_k(Θ, Φ, context) )

* terms add (gradient + σ-modification, gradient + optimal control modification, …);
* ``Γ`` belongs to the law and scales every term (scalar, one scalar per batch member,
  an ``(m, m)`` positive definite matrix, or one per member);
* ``dz`` is an optional dead zone on the error, ``Proj`` an optional projection;
* with ``exact=True`` (or an OCM term built with ``exact=True``) the terms that act
  along ``ΓΦ`` — gradient, OCM, output weighting, all of the form ``Φ (c + ΦᵀΘ N)`` —
  are integrated by :meth:`AdaptiveLaw.exact_update` instead of the explicit integrator:
  with ``e`` and ``Φ`` frozen over a step the scalar product ``w = ΦᵀΘ`` obeys the linear
  ODE ``dw/dt = s (c + w N)``, ``s = ΦᵀΓΦ``, solved exactly (exponential Euler).  This is
  the update of nguyen_ocm.md §2.5, ``θ_{k+1} = e^{−λΔt} θ_k + (1 − e^{−λΔt}) θ_target``,
  for any Γ and any number of outputs.  It keeps the equilibrium of the law exactly and is
  stable for any damping rate ``λΔt``, where explicit RK4 needs ``λΔt < 2.78`` (OCM at very
  large Γ).  Its price: the coupling between the weights and the error is first order in
  ``Δt`` (``e`` is frozen over the step), so it suits the overdamped regime it is meant for
  (λ well above the adaptive loop's oscillation frequency).  An undamped member — every
  damping matrix ``N`` zero, e.g. ν = 0 in a per-member ν sweep — is left to the explicit
  integrator, where the frozen-error update would be unstable at large Γ (a member-wise mask).
  ``exact`` may also be one flag per batch member: a sweep that mixes standard MRAC (whose
  sampled-data behaviour under RK4 is what is measured) with OCM at very large Γ integrates
  only the flagged members exactly.
  (A splitting that integrates only the damping exactly and the gradient with RK4 was
  rejected: with the plant in the loop it moves the law's equilibrium by a factor
  ``λΔt e^{−λΔt}/(1 − e^{−λΔt})`` — 0.26 at λΔt = 2.25 — which biases the tracking.)
  Other terms (σ, e-modification) stay explicit.

Sign convention
---------------
neuroadapt uses ``e = x − x_m`` (plant minus reference model) and adaptive signals that
enter the control with a minus sign, ``u = … − Θᵀφ(x)``.  With ``de/dt = A_c e −
B Θ̃ᵀΦ`` the standard MRAC law is then ``dΘ/dt = +Γ Φ eᵀ P B``, which is the
``−Γ Φ eᵀ P B`` of papers that write ``e = x_m − x`` (Nguyen 2008).

Context
-------
Constants (bound once): ``P`` (n, n), ``B`` (n, p), ``A_c`` (n, n), …;
signals (each evaluation): ``e`` (B, n), …  A term lists what it ``requires``; a
missing entry is a :class:`~neuroadapt.errors.BuildError` when the loop is built.
"""
from __future__ import annotations

from typing import Dict, Iterable, Mapping, Optional, Sequence, Union

import numpy as np
import torch

from .._validate import as_tensor, check_pd
from ..errors import BuildError, ConfigError

Tensor = torch.Tensor


def per_member(value, field: str, allow_zero: bool = True) -> Tensor:
    """A non-negative scalar or a ``(B,)`` array of them, as a tensor shaped ``(1|B, 1, 1)``."""
    v = as_tensor(value, field)
    if v.ndim > 1:
        raise ConfigError(field, f"expected a scalar or one value per batch member, got shape {tuple(v.shape)}")
    if (v < 0).any() or (not allow_zero and (v == 0).any()):
        raise ConfigError(field, f"must be {'>= 0' if allow_zero else '> 0'}, got {v.tolist()}")
    return v.reshape(-1, 1, 1)


class LawTerm:
    """One additive term ``y(Θ, Φ, ctx)`` of ``dΘ/dt = Γ Σ y``; subclass and implement :meth:`__call__`.

    Attributes
    ----------
    requires : tuple of str
        Context entries the term reads (constants or signals).
    stiff : bool
        True when the term is integrated by :meth:`exact_flow` instead of the explicit integrator.
    """

    requires: Sequence[str] = ()
    stiff: bool = False
    #: True for terms of the form ``Φ (c + ΦᵀΘ N)`` (see :meth:`phi_row`), which the exact update integrates.
    phi_direction: bool = False

    def bind(self, const: Mapping[str, Tensor], m: int, p: int) -> None:
        """Precompute from the constant context (called once)."""

    def __call__(self, Theta: Tensor, Phi: Tensor, ctx: Mapping[str, Tensor]) -> Tensor:
        raise NotImplementedError

    def phi_row(self, ctx, p: int):
        """For ``phi_direction`` terms: ``(c, N)`` with ``y = Φ (c + ΦᵀΘ N)``; ``c`` (B, p) or None,
        ``N`` (p, p) / (B, p, p) or None (``N`` must equal :meth:`damping`)."""
        raise NotImplementedError(f"{type(self).__name__} is not of the form Φ (c + ΦᵀΘ N)")

    def damping(self, p: int):
        """The constant damping matrix ``N`` of a ``phi_direction`` term (None when it has none)."""
        return None

    def describe(self) -> dict:
        return {"type": getattr(self, "type_name", type(self).__name__)}


class Projection:
    """Base of projections wrapping a law's rate; see :mod:`neuroadapt.laws.projection`."""

    requires_diagonal_gamma = False

    def bind(self, m: int, p: int) -> None:
        pass

    def __call__(self, Theta: Tensor, rate: Tensor, gamma_apply) -> Tensor:
        raise NotImplementedError

    def post_step(self, Theta: Tensor) -> Tensor:
        """Map a state that left the set by integration error back onto it."""
        return Theta

    def contains(self, Theta: Tensor, tol: float = 0.0) -> Tensor:
        raise NotImplementedError


class DeadZone:
    """Dead zone on the tracking error: adaptation is off while ``‖e‖ ≤ e0``.

    With ``width > 0`` the switch is a continuous ramp ``clip((‖e‖ − e0)/width, 0, 1)``
    (Lipschitz, better for fixed-step integration); ``width = 0`` is the hard switch.
    """

    requires = ("e",)

    def __init__(self, e0: float, width: float = 0.0):
        from .._validate import nonneg

        self.e0 = nonneg(e0, "law.dead_zone.e0")
        self.width = nonneg(width, "law.dead_zone.width")

    def __call__(self, ctx) -> Tensor:
        en = torch.linalg.vector_norm(ctx["e"].reshape(ctx["e"].shape[0], -1), dim=1)
        if self.width > 0:
            f = ((en - self.e0) / self.width).clamp(0.0, 1.0)
        else:
            f = (en > self.e0).to(en.dtype)
        return f.reshape(-1, 1, 1)


class AdaptiveLaw:
    """``dΘ/dt = Proj(dz · Γ Σ terms)`` — see the module docstring.

    Parameters
    ----------
    Gamma : float, (B,), (m, m) or (B, m, m)
        Adaptation gain: positive scalar, per-member positive scalars, or symmetric positive
        definite matrices.  A ``(B,)`` vector is distinguished from ``(m, m)`` by its dimension.
    terms : sequence of LawTerm
    projection : Projection, optional
    dead_zone : DeadZone, optional
    exact : bool or sequence of bool (B,)
        Integrate the terms along ``ΓΦ`` exactly (see the module docstring); also switched on by
        any term built with ``exact=True``.  One flag per batch member integrates only the flagged
        members exactly, the others with the loop's explicit integrator.  Either way a member
        without damping (every ``N`` zero) stays explicit.
    """

    def __init__(self, Gamma, terms: Iterable[LawTerm], projection: Optional[Projection] = None,
                 dead_zone: Optional[DeadZone] = None, exact: Union[bool, Sequence[bool]] = False):
        self.terms = list(terms)
        if not self.terms:
            raise ConfigError("law.terms", "needs at least one term (for example [{type: gradient}])")
        for i, t in enumerate(self.terms):
            if not isinstance(t, LawTerm):
                raise ConfigError(f"law.terms[{i}]", f"expected a LawTerm, got {t!r}")
        G = as_tensor(Gamma, "law.Gamma")
        if G.numel() == 0:
            raise ConfigError("law.Gamma", f"is empty (shape {tuple(G.shape)}); give a number, one per member, or "
                                           f"an (m, m) positive definite matrix")
        if G.ndim == 0:
            if G.item() <= 0:
                raise ConfigError("law.Gamma", f"must be > 0, got {G.item()!r}")
            self.gamma_kind = "scalar"
        elif G.ndim == 1:
            if (G <= 0).any():
                raise ConfigError("law.Gamma", f"per-member gains must be > 0, got {G.tolist()}")
            self.gamma_kind = "member"
        elif G.ndim in (2, 3):
            check_pd(G, "law.Gamma")
            self.gamma_kind = "matrix" if G.ndim == 2 else "member_matrix"
        else:
            raise ConfigError("law.Gamma", f"expected a scalar, (B,), (m, m) or (B, m, m), got shape {tuple(G.shape)}")
        self.Gamma = G
        if isinstance(exact, (bool, np.bool_)):
            self.member_exact = None
            flag = bool(exact)
        else:
            try:
                flags = np.asarray(exact)
            except (TypeError, ValueError):
                flags = np.asarray(None)
            if flags.ndim != 1 or flags.size == 0 or flags.dtype != bool:
                raise ConfigError("law.exact", f"expected true, false or one flag per batch member, got {exact!r}")
            self.member_exact = torch.as_tensor(flags)
            flag = bool(flags.any())
        self.exact = flag or any(t.stiff for t in self.terms)
        if self.exact and not any(t.phi_direction for t in self.terms):
            raise ConfigError("law.exact", "exact integration needs a term along ΓΦ (gradient, ocm, output_weighting)")
        self.projection = projection
        self.dead_zone = dead_zone
        self.const: Dict[str, Tensor] = {}
        self._bound = False

    def check_batch(self, batch: int) -> None:
        """Raise :class:`ConfigError` unless every per-member value (Γ, the terms' σ, μ, ν…) has 1 or
        ``batch`` entries; called by the loop before a run of ``batch`` members."""
        if self.gamma_kind in ("member", "member_matrix") and self.Gamma.shape[0] not in (1, batch):
            raise ConfigError("law.Gamma", f"has {self.Gamma.shape[0]} per-member values but the batch is {batch}")
        if self.member_exact is not None and self.member_exact.numel() not in (1, batch):
            raise ConfigError("law.exact", f"has {self.member_exact.numel()} per-member flags but the batch is {batch}")
        for i, t in enumerate(self.terms):
            for name, v in vars(t).items():
                if isinstance(v, Tensor) and v.ndim == 3 and v.shape[1:] == (1, 1) and v.shape[0] not in (1, batch):
                    raise ConfigError(f"law.terms[{i}].{name}", f"has {v.shape[0]} per-member values but the batch "
                                                                f"is {batch}")

    # ---------------------------------------------------------------- binding
    @property
    def requires(self) -> set:
        req = set()
        for t in self.terms:
            req |= set(t.requires)
        if self.dead_zone is not None:
            req |= set(self.dead_zone.requires)
        return req

    def bind(self, const: Mapping[str, Tensor], signals: Iterable[str], m: int, p: int, owner: str = "controller"):
        """Check that the context has what every term needs and precompute; ``m`` features, ``p`` outputs."""
        have = set(const) | set(signals)
        for i, t in enumerate(self.terms):
            missing = [r for r in t.requires if r not in have]
            if missing:
                raise BuildError(f"law.terms[{i}] ({type(t).__name__}) needs {missing} but {owner} provides only "
                                 f"{sorted(have)}")
        if self.dead_zone is not None and "e" not in have:
            raise BuildError(f"law.dead_zone needs the error 'e' but {owner} provides only {sorted(have)}")
        if self.gamma_kind in ("matrix", "member_matrix") and self.Gamma.shape[-1] != m:
            raise ConfigError("law.Gamma", f"is {tuple(self.Gamma.shape[-2:])} but the network has {m} features")
        if self.projection is not None:
            if self.projection.requires_diagonal_gamma and self.gamma_kind in ("matrix", "member_matrix"):
                G = self.Gamma
                if not torch.allclose(G, torch.diag_embed(torch.diagonal(G, dim1=-2, dim2=-1))):
                    raise ConfigError("law.projection", "box projection needs a scalar or diagonal Gamma")
            self.projection.bind(m, p)
        self.const = {k: torch.as_tensor(v, dtype=torch.float64) for k, v in const.items()}
        if "P" in self.const and "B" in self.const:
            self.const["PB"] = self.const["P"] @ self.const["B"]
        for t in self.terms:
            t.bind(self.const, m, p)
        self.m, self.p = m, p
        # the damping matrix N of the terms along ΓΦ is constant (ν and BᵀPA_c⁻¹B are fixed at build time), so the
        # members the exact update integrates (damped, and flagged when flags are given) and whether N is diagonal
        # are decided once here: the update has no branch on tensor values
        N = self._damping(p, torch.float64, "cpu")
        mask = N.flatten(1).abs().amax(1) > 0  # (1|B,)
        if self.member_exact is not None:
            if mask.numel() not in (1, self.member_exact.numel()):
                raise ConfigError("law.exact", f"has {self.member_exact.numel()} flags but the law's damping has "
                                               f"{mask.numel()} members")
            mask = mask & self.member_exact
        self._mask3 = mask.reshape(-1, 1, 1)
        self._all_exact = self.exact and bool(mask.all())
        self._none_exact = not (self.exact and bool(mask.any()))
        off = (N - torch.diag_embed(torch.diagonal(N, dim1=-2, dim2=-1))).abs().max().item()
        self._diag_N = p == 1 or off <= 1e-13 * max(1.0, N.abs().max().item())
        self._bound = True
        return self

    @property
    def has_stiff(self) -> bool:
        """True when part of the law is integrated by :meth:`exact_update`."""
        return self.exact

    # ---------------------------------------------------------------- Γ
    def gamma_apply(self, Y: Tensor) -> Tensor:
        """``Γ Y`` for ``Y`` of shape ``(B, m, k)``."""
        G = self.Gamma.to(Y.dtype)
        if self.gamma_kind == "scalar":
            return G * Y
        if self.gamma_kind == "member":
            return G.reshape(-1, 1, 1) * Y
        if self.gamma_kind == "matrix":
            return torch.matmul(G, Y)
        return torch.bmm(G.expand(Y.shape[0], -1, -1) if G.shape[0] == 1 else G, Y)

    # ---------------------------------------------------------------- evaluation
    def context(self, signals: Mapping[str, Tensor]) -> Dict[str, Tensor]:
        ctx = dict(self.const)
        ctx.update(signals)
        if "e" in ctx and "PB" in ctx:
            e = ctx["e"]
            ctx["ePB"] = e @ ctx["PB"].to(e.dtype)
        return ctx

    def rate(self, Theta: Tensor, Phi: Tensor, signals: Mapping[str, Tensor]) -> Tensor:
        """Explicit part of ``dΘ/dt``: ``(B, m, p)`` — every term for the explicit members, the terms not along
        ``ΓΦ`` for the members the exact update integrates (one pass over the terms)."""
        if not self._bound:
            raise BuildError("adaptive law used before bind(); the controller must bind it when the loop is built")
        ctx = self.context(signals)
        y = None
        for t in self.terms:
            v = t(Theta, Phi, ctx)
            if t.phi_direction and not self._none_exact:
                if self._all_exact:
                    continue
                v = torch.where(self._mask3.to(v.device), torch.zeros_like(v), v)
            y = v if y is None else y + v
        if y is None:
            y = torch.zeros_like(Theta)
        r = self.gamma_apply(y)
        if self.dead_zone is not None:
            r = self.dead_zone(ctx) * r
        if self.projection is not None:
            r = self.projection(Theta, r, self.gamma_apply)
        return r

    def full_rate(self, Theta: Tensor, Phi: Tensor, signals: Mapping[str, Tensor]) -> Tensor:
        """``dΘ/dt`` with every term, stiff ones included (for analysis and tests)."""
        ctx = self.context(signals)
        y = sum(t(Theta, Phi, ctx) for t in self.terms)
        r = self.gamma_apply(y)
        if self.dead_zone is not None:
            r = self.dead_zone(ctx) * r
        if self.projection is not None:
            r = self.projection(Theta, r, self.gamma_apply)
        return r

    def _damping(self, p: int, dtype, device) -> Tensor:
        """Sum of the constant damping matrices ``N`` of the terms along ΓΦ, ``(1|B, p, p)``."""
        N = torch.zeros(1, p, p, dtype=dtype, device=device)
        for t in self.terms:
            if t.phi_direction:
                Ni = t.damping(p)
                if Ni is not None:
                    N = N + (Ni if Ni.ndim == 3 else Ni.unsqueeze(0)).to(dtype=dtype, device=device)
        return N

    def exact_mask(self, dtype=torch.float64, device="cpu") -> Tensor:
        """Per member (``(1|B, 1, 1)``): 1 where the exact update integrates the terms along ΓΦ (the member is
        damped — some damping matrix is non-zero — and flagged, when ``exact`` gave flags), 0 where it stays
        with the explicit integrator."""
        if not self._bound:
            raise BuildError("adaptive law used before bind(); the controller must bind it when the loop is built")
        on = self._mask3 if self.exact else torch.zeros_like(self._mask3)
        return on.to(dtype=dtype, device=device)

    def exact_update(self, Theta: Tensor, Phi: Tensor, signals: Mapping[str, Tensor], dt: float) -> Tensor:
        """Integrate the terms along ``ΓΦ`` exactly over ``dt`` with ``e`` and ``Φ`` frozen for the members of
        :meth:`exact_mask`, then apply the projection's :meth:`~Projection.post_step`.

        With ``y = Φ (c + wN)``, ``w = ΦᵀΘ`` (B, p) and ``s = ΦᵀΓΦ``:
        ``dw/dt = s (c + w N)``, so ``ΔΘ = ΓΦ · (c + wN) Δt φ₁(s N Δt)``, ``φ₁(Z) = Z⁻¹(e^Z − I)``
        (elementwise when ``N`` is diagonal, by a block matrix exponential otherwise).
        No division by ``s``: ``Φ = 0`` gives ``ΔΘ = 0``.
        """
        if self._none_exact:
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
        if self._diag_N:
            n = torch.diagonal(N, dim1=-2, dim2=-1)  # (1|B, p)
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
            phi1 = torch.linalg.matrix_exp(aug)[:, :p, p:]  # φ₁(Z)
            inc = dt * torch.bmm(rowrate.unsqueeze(1), phi1).squeeze(1)
        if dz is not None:
            inc = inc * dz.unsqueeze(1)
        new = self.post_step(Theta + GPhi.unsqueeze(2) * inc.unsqueeze(1))
        if self._all_exact:
            return new
        return torch.where(self._mask3.to(Theta.device), new, self.post_step(Theta))

    def post_step(self, Theta: Tensor) -> Tensor:
        return self.projection.post_step(Theta) if self.projection is not None else Theta

    def describe(self) -> dict:
        d = {"Gamma": self.Gamma.tolist(), "terms": [t.describe() for t in self.terms]}
        if self.member_exact is not None:
            d["exact"] = self.member_exact.tolist()
        if self.projection is not None:
            d["projection"] = type(self.projection).__name__
        return d
