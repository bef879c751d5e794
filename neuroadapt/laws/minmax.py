"""Min–max tuning functions for nonlinearly parametrized (NLP) adaptive systems.

Annaswamy, Skantze, Loh et al., "Stable adaptive systems in the presence of nonlinear
parametrization", ch. 9 of *Adaptive Control Systems* (Tao & Lewis, eds., 2001); see
``papers/annaswamy_nlp_minmax.md`` §2.4.  For a sign ``σ ∈ {−1, +1}``, an estimate ``θ̂``
and a known function ``f(φ, θ)`` the tuning functions are

    a₀ = min_ω max_{θ∈Θ} J(ω, θ),   ω₀ = argmin_ω max_{θ∈Θ} J(ω, θ),
    J(ω, θ) = σ [ f(φ, θ) − f(φ, θ̂) + ωᵀ(θ̂ − θ) ]                          (A.1, 9.14–9.15)

Every function here is batched over a leading dimension ``B`` (one row per batch member
or per sample) and returns ``(a0, omega0)``:

* :func:`lemma31` — scalar θ, σf convex (chord, eqs. 9.16–9.17) or concave (gradient);
* :func:`lemma33` — vector θ on a simplex, σf convex (linear system ``G x = b``, A.13–A.19);
* :func:`concave_cover` — scalar θ, any f (Lemma 3.4, eqs. 9.25–9.28) on a grid;
* :func:`vertex_minmax` — vector θ, candidate maximizers given (box corners, or a grid of
  θ): the exact small LP solved by enumerating its basic solutions, in torch;
* :func:`minmax_lp` — the same LP with :func:`scipy.optimize.linprog` (HiGHS), one per member;
* :func:`brute_force_minmax` — the test oracle: ``min_ω max_θ J`` on a θ grid, the outer
  minimum of the convex function ``ω ↦ max_θ J`` found by a grid then a local refinement;
* :func:`minmax_scalar` — dispatcher for a user ``f`` with curvature declared
  (``"convex"``/``"concave"``, meaning f itself) or detected (``"auto"``: Lemma 3.1 where
  σf is convex or concave on the grid, the concave cover otherwise).

Shapes: ``theta_hat`` ``(B,)`` (scalar θ) or ``(B, m)``; ``sigma`` ``(B,)`` with entries ±1;
returns ``a0`` ``(B,)`` and ``omega0`` ``(B,)`` or ``(B, m)``.  ``a0 ≥ 0`` always.
"""
from __future__ import annotations

from itertools import combinations
from typing import Callable, Optional, Sequence

import numpy as np
import torch

from ..errors import ConfigError

Tensor = torch.Tensor

__all__ = ["sat", "dead_zone_error", "lemma31", "lemma33", "concave_cover", "vertex_minmax", "minmax_lp",
           "brute_force_minmax", "minmax_scalar", "detect_curvature", "max_J"]


def sat(x: Tensor) -> Tensor:
    """``sat(x) = x`` for ``|x| ≤ 1``, ``sign(x)`` otherwise (sheet §2.1)."""
    return torch.clamp(x, -1.0, 1.0)


def dead_zone_error(e_c: Tensor, eps: float) -> Tensor:
    """Tuning error (9.44): ``e_ε = e_c − ε sat(e_c/ε)``; zero in the band ``|e_c| ≤ ε``."""
    return e_c - eps * sat(e_c / eps)


def _t(x, like: Optional[Tensor] = None) -> Tensor:
    if isinstance(x, Tensor):
        return x
    dtype = like.dtype if like is not None else torch.float64
    return torch.as_tensor(x, dtype=dtype)


def lemma31(f_min: Tensor, f_max: Tensor, f_hat: Tensor, df_hat: Tensor, theta_hat: Tensor, theta_min,
            theta_max, sigma: Tensor, convex: Tensor):
    """Lemma 3.1 (eqs. 9.16–9.17): closed-form min–max for scalar θ ∈ [θ_min, θ_max].

    Parameters
    ----------
    f_min, f_max : (B,)
        ``f(φ, θ_min)`` and ``f(φ, θ_max)`` — end-point values, not extreme values.
    f_hat, df_hat : (B,)
        ``f(φ, θ̂)`` and ``∂f/∂θ(φ, θ̂)``.
    theta_hat : (B,)
        Estimate, in ``[θ_min, θ_max]``.
    theta_min, theta_max : float or (B,)
    sigma : (B,)
        ±1.
    convex : (B,) bool
        True where ``σ f(φ, ·)`` is convex on Θ (chord case); False where it is concave
        (gradient case).

    Returns
    -------
    a0 : (B,)
        ``σ [f_min + ω₀(θ̂ − θ_min) − f̂] ≥ 0`` (chord case), 0 (gradient case).
    omega0 : (B,)
        Chord slope ``(f_max − f_min)/(θ_max − θ_min)`` or gradient ``∂f/∂θ(θ̂)``.
    """
    theta_min = _t(theta_min, f_min)
    theta_max = _t(theta_max, f_min)
    chord = (f_max - f_min) / (theta_max - theta_min)
    a_chord = sigma * (f_min + chord * (theta_hat - theta_min) - f_hat)
    a0 = torch.where(convex, a_chord.clamp_min(0.0), torch.zeros_like(a_chord))
    omega0 = torch.where(convex, chord, df_hat)
    return a0, omega0


def lemma33(f_vertices: Tensor, f_hat: Tensor, theta_hat: Tensor, vertices: Tensor, sigma: Tensor):
    """Lemma 3.3 (A.13–A.19): vector θ on a simplex, ``σ f`` convex.

    Solves ``G x = b`` with rows ``G_j = [−1, σ(θ̂ − θ_Sj)ᵀ]``, ``b_j = σ(f̂ − f_Sj)``,
    ``x = [z, ωᵀ]ᵀ``: the constraints ``J(ω, θ_Sj) = z`` at every vertex.

    Parameters
    ----------
    f_vertices : (B, m+1)
        ``f(φ, θ_Sj)`` at the simplex vertices.
    f_hat : (B,)
    theta_hat : (B, m)
    vertices : (m+1, m) or (B, m+1, m)
        Affinely independent vertices θ_S1 … θ_S,m+1.
    sigma : (B,)

    Returns
    -------
    a0 : (B,) ``(G⁻¹b)₁``;  omega0 : (B, m) ``(G⁻¹b)_{2:m+1}``.
    """
    B, m = theta_hat.shape
    V = vertices if vertices.ndim == 3 else vertices.unsqueeze(0).expand(B, -1, -1)
    if V.shape[1:] != (m + 1, m):
        raise ConfigError("vertices", f"expected (m+1, m) = ({m + 1}, {m}) vertices, got {tuple(V.shape)}")
    s = sigma.reshape(B, 1)
    G = torch.cat([-torch.ones(B, m + 1, 1, dtype=theta_hat.dtype),
                   s.unsqueeze(-1) * (theta_hat.unsqueeze(1) - V)], dim=2)
    b = s * (f_hat.reshape(B, 1) - f_vertices)
    x = torch.linalg.solve(G, b.unsqueeze(-1)).squeeze(-1)
    return x[:, 0].clamp_min(0.0), x[:, 1:]


def concave_cover(theta_grid: Tensor, f_grid: Tensor, theta_hat: Tensor, f_hat: Tensor, df_hat: Tensor,
                  sigma: Tensor, margin: bool = False):
    """Lemma 3.4 (eqs. 9.25–9.28): min–max for any scalar f through the concave cover of σf.

    With ``g = σ f`` and ``ğ`` the smallest concave function above ``g`` on Θ (built from the
    grid points and ``θ̂``), ``a₀ = ğ(θ̂) − g(θ̂)`` and ``σω₀`` is the slope of ``ğ`` at ``θ̂``:
    the chord slope ``(f(θ_j) − f(θ_i))/(θ_j − θ_i)`` of the hull segment over θ̂, or the
    gradient ``∂f/∂θ(θ̂)`` where θ̂ is in the contact set (``a₀ = 0``).

    The cover value at θ̂ is ``max`` over grid pairs ``θ_i ≤ θ̂ ≤ θ_j`` of the chord
    interpolant — an O(N²) batched evaluation, exact for the grid's hull.

    Parameters
    ----------
    theta_grid : (N,) or (B, N)
        Increasing grid of Θ including both end points.
    f_grid : (B, N)
        ``f(φ, θ_k)``.
    theta_hat, f_hat, df_hat, sigma : (B,)
    margin : bool
        Add the largest hull error between grid points, ``max_k |ğ − g|`` estimated from the
        grid's second differences, so Lemma 3.2's inequality holds despite the grid (§2.4 step 6).

    Returns
    -------
    a0 : (B,), omega0 : (B,)
    """
    B = f_grid.shape[0]
    th = theta_grid if theta_grid.ndim == 2 else theta_grid.unsqueeze(0).expand(B, -1)
    s = sigma.reshape(B, 1)
    g = s * f_grid                                                    # (B, N)
    gh = (sigma * f_hat).reshape(B, 1)
    thh = theta_hat.reshape(B, 1)
    # left candidates: grid points θ_i ≤ θ̂ plus θ̂ itself; right: θ_j ≥ θ̂ plus θ̂
    thL = torch.cat([th, thh], 1)
    gL = torch.cat([g, gh], 1)
    okL = thL <= thh
    okR = thL >= thh
    ti, tj = thL.unsqueeze(2), thL.unsqueeze(1)                      # (B, N+1, 1), (B, 1, N+1)
    gi, gj = gL.unsqueeze(2), gL.unsqueeze(1)
    span = tj - ti
    safe = torch.where(span > 0, span, torch.ones_like(span))
    lam = (thh.unsqueeze(2) - ti) / safe
    interp = torch.where(span > 0, gi + lam * (gj - gi), torch.maximum(gi, gj))
    valid = okL.unsqueeze(2) & okR.unsqueeze(1)
    # a degenerate pair (span 0) is only meaningful at θ̂ itself
    valid = valid & ((span > 0) | ((ti == thh.unsqueeze(2)) & (tj == thh.unsqueeze(1))))
    interp = torch.where(valid, interp, torch.full_like(interp, -float("inf")))
    flat = interp.reshape(B, -1)
    best, idx = flat.max(1)
    n1 = thL.shape[1]
    i, j = idx // n1, idx % n1
    ti_b = thL.gather(1, i.unsqueeze(1)).squeeze(1)
    tj_b = thL.gather(1, j.unsqueeze(1)).squeeze(1)
    fL = torch.cat([f_grid, f_hat.reshape(B, 1)], 1)
    fi_b = fL.gather(1, i.unsqueeze(1)).squeeze(1)
    fj_b = fL.gather(1, j.unsqueeze(1)).squeeze(1)
    a0 = (best - sigma * f_hat).clamp_min(0.0)
    spanb = tj_b - ti_b
    chord = (fj_b - fi_b) / torch.where(spanb > 0, spanb, torch.ones_like(spanb))
    # contact set: θ̂ is (numerically) on the cover -> gradient
    scale = g.abs().amax(1).clamp_min(1e-300)
    contact = (a0 <= 1e-12 * scale) | (spanb <= 0)
    omega0 = torch.where(contact, df_hat, chord)
    a0 = torch.where(contact, torch.zeros_like(a0), a0)
    if margin:
        d2 = (g[:, 2:] - 2 * g[:, 1:-1] + g[:, :-2]).abs().amax(1) if g.shape[1] > 2 else torch.zeros_like(a0)
        a0 = a0 + 0.25 * d2
    return a0, omega0


def max_J(omega: Tensor, theta_grid: Tensor, f_grid: Tensor, theta_hat: Tensor, f_hat: Tensor,
          sigma: Tensor) -> Tensor:
    """``max_k J(ω, θ_k)`` over grid points (the left side of Lemma 3.2's inequality).

    Shapes: omega ``(B,)`` or ``(B, m)``; theta_grid ``(N,)``/``(B, N)`` for scalar θ or
    ``(N, m)``/``(B, N, m)``; f_grid ``(B, N)``; theta_hat ``(B,)`` or ``(B, m)``.
    """
    B = f_grid.shape[0]
    if theta_hat.ndim == 1:
        th = theta_grid if theta_grid.ndim == 2 else theta_grid.unsqueeze(0).expand(B, -1)
        lin = omega.reshape(B, 1) * (theta_hat.reshape(B, 1) - th)
    else:
        th = theta_grid if theta_grid.ndim == 3 else theta_grid.unsqueeze(0).expand(B, -1, -1)
        lin = torch.einsum("bm,bnm->bn", omega, theta_hat.unsqueeze(1) - th)
    return (sigma.reshape(B, 1) * (f_grid - f_hat.reshape(B, 1) + lin)).amax(1)


def vertex_minmax(points: Tensor, f_points: Tensor, theta_hat: Tensor, f_hat: Tensor, sigma: Tensor):
    """Exact min–max when the maximizer over Θ is among K candidate points (box corners, a grid).

    ``min_{z,ω} z`` s.t. ``σ[f_k − f̂ + ωᵀ(θ̂ − θ_k)] ≤ z`` for every k — a linear program
    in ``(z, ω) ∈ R^{m+1}``.  When ``θ̂`` lies in the convex hull of the points the LP is
    bounded and an optimum sits at a basic solution: ``m+1`` active constraints.  All
    ``C(K, m+1)`` bases are solved as one batched linear system and the feasible one with the
    smallest ``z`` is kept.  Meant for small K (the four corners of a 2-D box: 4 systems).

    Parameters
    ----------
    points : (K, m) or (B, K, m)
    f_points : (B, K)
    theta_hat : (B, m)
    f_hat, sigma : (B,)

    Returns
    -------
    a0 : (B,), omega0 : (B, m)
    """
    B, m = theta_hat.shape
    P = points if points.ndim == 3 else points.unsqueeze(0).expand(B, -1, -1)
    K = P.shape[1]
    if K < m + 1:
        raise ConfigError("points", f"need at least m+1 = {m + 1} candidate points, got {K}")
    combos = torch.tensor(list(combinations(range(K), m + 1)), dtype=torch.long)  # (C, m+1)
    C = combos.shape[0]
    s = sigma.reshape(B, 1)
    # constraint rows:  -z + σ(θ̂-θ_k)ᵀω <= σ(f̂ - f_k)
    rows = torch.cat([-torch.ones(B, K, 1, dtype=theta_hat.dtype), s.unsqueeze(-1) * (theta_hat.unsqueeze(1) - P)], 2)
    rhs = s * (f_hat.reshape(B, 1) - f_points)                                   # (B, K)
    G = rows[:, combos]                                                         # (B, C, m+1, m+1)
    b = rhs[:, combos]                                                          # (B, C, m+1)
    det = torch.linalg.det(G)
    ok = det.abs() > 1e-12 * (G.abs().amax((-1, -2)) ** (m + 1)).clamp_min(1e-300)
    Gs = torch.where(ok[..., None, None], G, torch.eye(m + 1, dtype=G.dtype).expand_as(G))
    x = torch.linalg.solve(Gs, b.unsqueeze(-1)).squeeze(-1)                      # (B, C, m+1)
    lhs = torch.einsum("bkj,bcj->bck", rows, x)                                 # (B, C, K)
    tol = 1e-9 * (rhs.abs().amax(1, keepdim=True).unsqueeze(-1) + 1.0)
    feas = ok & (lhs <= rhs.unsqueeze(1) + tol).all(-1)
    z = torch.where(feas, x[..., 0], torch.full_like(x[..., 0], float("inf")))
    best, ib = z.min(1)
    xb = x[torch.arange(B), ib]
    return xb[:, 0].clamp_min(0.0), xb[:, 1:]


def minmax_lp(points: Tensor, f_points: Tensor, theta_hat: Tensor, f_hat: Tensor, sigma: Tensor):
    """The vertex / grid linear program of :func:`vertex_minmax` solved by scipy's ``linprog``.

    One HiGHS solve per member (``B`` small: tests, a single run).  Same arguments and returns.
    """
    from scipy.optimize import linprog

    B, m = theta_hat.shape
    P = points if points.ndim == 3 else points.unsqueeze(0).expand(B, -1, -1)
    Pn, fn, thn, fhn, sn = (a.detach().cpu().numpy() for a in (P, f_points, theta_hat, f_hat, sigma))
    a0 = np.zeros(B)
    om = np.zeros((B, m))
    c = np.zeros(m + 1)
    c[0] = 1.0
    for b in range(B):
        A = np.concatenate([-np.ones((Pn.shape[1], 1)), sn[b] * (thn[b][None, :] - Pn[b])], 1)
        ub = sn[b] * (fhn[b] - fn[b])
        res = linprog(c, A_ub=A, b_ub=ub, bounds=[(None, None)] * (m + 1), method="highs")
        if not res.success:
            raise ConfigError("minmax_lp", f"linprog failed for member {b}: {res.message}")
        a0[b] = max(res.x[0], 0.0)
        om[b] = res.x[1:]
    return torch.as_tensor(a0, dtype=theta_hat.dtype), torch.as_tensor(om, dtype=theta_hat.dtype)


def brute_force_minmax(J: Callable[[np.ndarray, np.ndarray], np.ndarray], theta_samples: np.ndarray,
                       omega_lo, omega_hi, n_omega: int = 401):
    """Test oracle: ``min_ω max_θ J(ω, θ)`` with θ on a sample set, for one problem.

    ``ω ↦ max_θ J(ω, θ)`` is convex (a maximum of affine functions of ω), so a grid over the
    box ``[omega_lo, omega_hi]`` followed by a zooming grid (vector ω) or a bounded scalar search
    from the best grid point finds its minimum.

    Parameters
    ----------
    J : callable
        ``J(omega (n_w, m), theta (N, m)) -> (n_w, N)``.
    theta_samples : (N, m)
    omega_lo, omega_hi : (m,)
        Search box for ω (must contain the optimum).
    n_omega : int
        Grid points per ω coordinate.

    Returns
    -------
    a0 : float, omega0 : ndarray (m,)
    """
    from scipy.optimize import minimize_scalar

    lo = np.atleast_1d(np.asarray(omega_lo, float))
    hi = np.atleast_1d(np.asarray(omega_hi, float))
    m = lo.size
    axes = [np.linspace(lo[i], hi[i], n_omega if m == 1 else max(41, int(round(n_omega ** (1 / m)) * 3)))
            for i in range(m)]
    W = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, m)
    h = J(W, theta_samples).max(1)
    k = int(np.argmin(h))

    def hfun(w):
        return float(J(np.atleast_2d(w), theta_samples).max(1)[0])

    if m == 1:
        step = (hi[0] - lo[0]) / (len(axes[0]) - 1)
        res = minimize_scalar(lambda w: hfun(np.array([w])), bounds=(W[k, 0] - step, W[k, 0] + step),
                              method="bounded", options={"xatol": 1e-13 * max(1.0, abs(W[k, 0])) + 1e-16})
        w_best = np.array([res.x])
    else:
        # zoom: a grid of 21^m points around the incumbent, the box shrinking by 1/4 per round
        # (the function is convex, so the minimum stays within two cells of the best point)
        w_best = W[k].copy()
        half = (hi - lo) / (len(axes[0]) - 1) * 2
        for _ in range(60):
            ax = [np.linspace(w_best[i] - half[i], w_best[i] + half[i], 21) for i in range(m)]
            Wz = np.stack(np.meshgrid(*ax, indexing="ij"), -1).reshape(-1, m)
            hz = J(Wz, theta_samples).max(1)
            w_best = Wz[int(np.argmin(hz))]
            half = half / 4
            if half.max() < 1e-11:
                break
    a_best = hfun(w_best)
    if h[k] < a_best:
        a_best, w_best = float(h[k]), W[k]
    return a_best, w_best


def _detect_curvature(theta_grid: Tensor, g_grid: Tensor, tol: float = 1e-12) -> Tensor:
    B = g_grid.shape[0]
    th = theta_grid if theta_grid.ndim == 2 else theta_grid.unsqueeze(0).expand(B, -1)
    slope = (g_grid[:, 1:] - g_grid[:, :-1]) / (th[:, 1:] - th[:, :-1])
    ds = slope[:, 1:] - slope[:, :-1]
    scale = slope.abs().amax(1, keepdim=True).clamp_min(1e-300) * tol
    cvx = (ds >= -scale).all(1)
    ccv = (ds <= scale).all(1)
    return torch.where(cvx, torch.ones(B, dtype=torch.long), torch.where(ccv, -torch.ones(B, dtype=torch.long),
                                                                            torch.zeros(B, dtype=torch.long)))


def detect_curvature(theta_grid: Tensor, g_grid: Tensor, tol: float = 1e-12) -> Tensor:
    """Curvature of sampled ``g_k = g(θ_k)`` on an increasing grid ``θ_k``.

    Returns (B,) long: +1 where the slopes never decrease (convex), −1 where they never
    increase (concave), 0 otherwise.  An affine g reads as convex (both of Lemma 3.1's cases
    then give the same a₀ = 0 and ω₀).
    """
    return _detect_curvature(theta_grid, g_grid, tol)


def _grad_theta(f: Callable, phi, theta: Tensor) -> Tensor:
    with torch.enable_grad():
        th = theta.detach().clone().requires_grad_(True)
        val = f(phi, th)
        (g,) = torch.autograd.grad(val.sum(), th)
    return g.detach()


def minmax_scalar(f: Callable[[object, Tensor], Tensor], phi, theta_hat: Tensor, theta_min: float,
                  theta_max: float, sigma: Tensor, curvature: str | Tensor = "auto", df: Optional[Callable] = None,
                  n_grid: int = 201, log_grid: bool = False):
    """Tuning functions ``(a₀, ω₀)`` for a user function ``f(φ, θ)`` of a scalar θ.

    Parameters
    ----------
    f : callable
        ``f(phi, theta (B,)) -> (B,)`` (or ``theta (B, N) -> (B, N)`` for the grid) in torch.
    phi : anything ``f`` accepts (batched by ``f``)
    theta_hat : (B,)
    theta_min, theta_max : float
    sigma : (B,)
        ±1 (``sign(α e_ε)`` in 9.51).
    curvature : {"convex", "concave", "auto"} or (B,) tensor of ±1
        Curvature of **f** in θ (declared).  ``"auto"`` evaluates f on a grid, uses Lemma 3.1
        where σf is convex or concave and the concave cover (Lemma 3.4) elsewhere.
    df : callable, optional
        ``∂f/∂θ(phi, theta)``; autograd is used when omitted.
    n_grid : int
        Grid size for ``"auto"``.
    log_grid : bool
        Log-spaced grid (θ_min > 0), for f varying over decades.

    Returns
    -------
    a0 : (B,), omega0 : (B,)
    """
    B = theta_hat.shape[0]
    dtype = theta_hat.dtype
    tmin = torch.full((B,), float(theta_min), dtype=dtype)
    tmax = torch.full((B,), float(theta_max), dtype=dtype)
    f_min, f_max, f_hat = f(phi, tmin), f(phi, tmax), f(phi, theta_hat)
    d_hat = df(phi, theta_hat) if df is not None else _grad_theta(f, phi, theta_hat)
    if isinstance(curvature, str):
        if curvature == "convex":
            c = torch.ones(B, dtype=dtype)
        elif curvature == "concave":
            c = -torch.ones(B, dtype=dtype)
        elif curvature == "auto":
            if log_grid:
                grid = torch.logspace(np.log10(theta_min), np.log10(theta_max), n_grid, dtype=dtype)
            else:
                grid = torch.linspace(float(theta_min), float(theta_max), n_grid, dtype=dtype)
            G = grid.unsqueeze(0).expand(B, -1)
            fg = f(phi, G)
            curv = _detect_curvature(grid, sigma.reshape(B, 1) * fg)
            a_h, w_h = concave_cover(grid, fg, theta_hat, f_hat, d_hat, sigma)
            a_l, w_l = lemma31(f_min, f_max, f_hat, d_hat, theta_hat, tmin, tmax, sigma, curv > 0)
            use31 = curv != 0
            return torch.where(use31, a_l, a_h), torch.where(use31, w_l, w_h)
        else:
            raise ConfigError("curvature", f"must be 'convex', 'concave', 'auto' or a ±1 tensor, got {curvature!r}")
    else:
        c = torch.as_tensor(curvature, dtype=dtype).reshape(-1).expand(B)
    # σ f convex  <=>  σ·c > 0
    return lemma31(f_min, f_max, f_hat, d_hat, theta_hat, tmin, tmax, sigma, sigma * c > 0)
