"""Adaptation health of a run: weight growth, excitation, and the Lyapunov function.

Computed from a recorded :class:`~neuroadapt.sim.Trajectory` after the run, so the loop
pays nothing for it.  For an adaptive controller with a law (``controller.law``) and
features ``phi``:

``weight_norm``
    ‖Θ̂(t)‖_F (every adapted weight tensor of the controller together, as in
    ``weight_norm_final``).
``proj_margin``
    Distance of Θ̂ to the projection's boundary: ``radius − ‖Θ̂‖_F`` for a norm ball, the
    smallest distance of a component to its face for a box (needs Θ̂ recorded in full).
    Negative means outside.
``excitation``
    λ_min of the window Gram matrix ``G(t) = (1/w) ∫_{t−w}^{t} φ φᵀ dτ`` (sliding window
    ``w``, default 1 s), evaluated every ``w / 10``; the integral is the rectangle rule on the
    recorded samples of ``phi``.  Small λ_min means the features do not excite every
    direction of Θ̂, the condition under which parameter drift and bursting occur.
``V_e``
    ``eᵀ P e`` with the controller's ``P`` (per member if ``P`` is).
``stack_sigma_min``
    σ_min of a concurrent-learning history stack (the controller's ``cl_sigma_min`` signal), when
    recorded: the excitation the recorded data give, which need not come from the current signals.
``V``, ``V_dot``, ``V_dot_bound``
    Only when the ideal weights Θ* are known (``theta_star``, e.g. the plant's ``W_true``
    with the exact regressor): ``V = eᵀPe + tr(Θ̃ᵀ Γ⁻¹ Θ̃)``, its numerical time derivative
    (central differences of the record) and the bound of the MRAC theorem for the gradient
    law, ``V̇ = −eᵀ Q e`` (Q from ``A_mᵀP + P A_m = −Q``).  Modification terms add
    ``2 tr(Θ̃ᵀ Γ⁻¹ Θ̇_mod)`` to V̇, so ``V_dot − V_dot_bound`` is ≈ 0 for the gradient law
    (integration and differencing error) and shows what a modification contributes.

:func:`health_metrics` turns the series into per-member scalars for ``metrics.json``.
"""
from __future__ import annotations

from typing import Dict, Optional

import numpy as np
import torch

from .metrics import WEIGHT_NAMES


def _weight_norm(traj) -> Optional[np.ndarray]:
    """(N, B) Frobenius norm over every recorded adapted weight tensor."""
    sq = None
    for k in WEIGHT_NAMES:
        if k in traj:
            v = traj[k]
            part = (v.reshape(v.shape[0], v.shape[1], -1) ** 2).sum(-1)
        elif k + ".norm" in traj:
            v = traj[k + ".norm"]
            part = v.reshape(v.shape[0], v.shape[1]) ** 2
        else:
            continue
        sq = part if sq is None else sq + part
    return None if sq is None else np.sqrt(sq)


def _proj_margin(traj, projection, wn: Optional[np.ndarray]) -> Optional[np.ndarray]:
    if projection is None:
        return None
    if hasattr(projection, "radius") and wn is not None:
        return float(projection.radius) - wn
    if hasattr(projection, "low") and "ctrl.Theta" in traj:
        th = traj["ctrl.Theta"]
        lo = projection.low.detach().cpu().numpy()
        hi = projection.high.detach().cpu().numpy()
        flat = th.reshape(th.shape[0], th.shape[1], -1)
        lo = np.broadcast_to(lo, th.shape[2:]).reshape(-1)
        hi = np.broadcast_to(hi, th.shape[2:]).reshape(-1)
        return np.minimum(flat - lo, hi - flat).min(-1)
    return None


def window_excitation(phi: np.ndarray, sample_period: float, window: float = 1.0,
                      every: Optional[float] = None):
    """λ_min of the sliding-window Gram matrix of the features.

    Parameters
    ----------
    phi : ndarray, shape (N, B, m)
        Recorded features, samples ``sample_period`` apart.
    sample_period : float
        Seconds between samples.
    window : float
        Window length ``w`` in seconds.
    every : float, optional
        Spacing of the evaluation instants (default ``w / 10``, at least one sample).

    Returns
    -------
    t_eval : ndarray, shape (K,)
        Ends of the windows (seconds from the first sample).
    lam_min : ndarray, shape (K, B)
        λ_min of ``(1/w) Σ φ φᵀ Δt`` over each window.
    """
    N, B, m = phi.shape
    nw = max(1, int(round(window / sample_period)))
    stride = max(1, int(round((every if every is not None else window / 10) / sample_period)))
    if N < nw:
        return np.zeros(0), np.zeros((0, B))
    # chunk sums of φφᵀ over `stride` samples, then window sums over whole chunks
    n_chunks = N // stride
    per = max(1, nw // stride)
    ph = torch.as_tensor(phi[: n_chunks * stride], dtype=torch.float64).reshape(n_chunks, stride, B, m)
    S = torch.einsum("ksbi,ksbj->kbij", ph, ph)  # (K, B, m, m)
    if n_chunks < per:
        return np.zeros(0), np.zeros((0, B))
    C = torch.cumsum(S, 0)
    W = C[per - 1:].clone()
    W[1:] -= C[:-per]
    G = W / (per * stride)  # (1/w) Σ φφᵀ Δt with w = per·stride·Δt
    # G is positive semi-definite: a negative λ_min is rounding noise (−5e-15 for an unexcited centre), so 0
    lam = np.maximum(torch.linalg.eigvalsh(G)[..., 0].numpy(), 0.0)
    t_eval = (np.arange(per - 1, n_chunks) + 1) * stride * sample_period
    return t_eval, lam


def adaptation_health(result, controller, window: float = 1.0, theta_star=None) -> Dict[str, np.ndarray]:
    """Series of the adaptation-health signals of one run (see the module docstring).

    Parameters
    ----------
    result : SimResult
    controller : Block
        The run's controller (its ``law``, ``P`` and ``Q`` are read when present).
    window : float
        Excitation window, seconds.
    theta_star : array (m, p) or (B, m, p), optional
        Ideal weights; enables ``V``, ``V_dot`` and ``V_dot_bound``.

    Returns
    -------
    dict
        ``t`` (N,), and where available ``weight_norm`` (N, B), ``proj_margin`` (N, B),
        ``excitation_t`` (K,), ``excitation`` (K, B), ``V_e`` (N, B), ``V``, ``V_dot``,
        ``V_dot_bound`` (N, B).
    """
    traj = result.trajectory
    out: Dict[str, np.ndarray] = {"t": traj.t}
    law = getattr(controller, "law", None)
    wn = _weight_norm(traj)
    if wn is not None:
        out["weight_norm"] = wn
    pm = _proj_margin(traj, getattr(law, "projection", None), wn)
    if pm is not None:
        out["proj_margin"] = pm
    if "phi" in traj and traj.t.size > 1:
        te, lam = window_excitation(traj["phi"], traj.sample_period, window)
        out["excitation_t"] = te
        out["excitation"] = lam
    if "cl_sigma_min" in traj:
        out["stack_sigma_min"] = traj["cl_sigma_min"]
    P = getattr(controller, "P", None)
    if "e" in traj and isinstance(P, torch.Tensor):
        e = traj["e"]
        Pn = P.detach().cpu().numpy()
        Ve = np.einsum("tbi,ij,tbj->tb", e, Pn, e) if Pn.ndim == 2 else np.einsum("tbi,bij,tbj->tb", e, Pn, e)
        out["V_e"] = Ve
        ts = None if theta_star is None else np.asarray(
            theta_star.detach().cpu().numpy() if isinstance(theta_star, torch.Tensor) else theta_star, dtype=float)
        if ts is not None and law is not None and "ctrl.Theta" in traj \
                and ts.shape[-2:] == traj["ctrl.Theta"].shape[-2:]:  # Θ* of the same weights (not a stacked Ŵ)
            th = traj["ctrl.Theta"]
            tt = th - ts  # (m, p) or (B, m, p) broadcast over the samples
            G = law.Gamma.detach().cpu().numpy()
            kind = law.gamma_kind
            if kind == "scalar":
                Vw = (tt ** 2).sum((2, 3)) / float(G)
            elif kind == "member":
                Vw = (tt ** 2).sum((2, 3)) / G[None, :]
            else:
                Gi = np.linalg.inv(G)
                Vw = (np.einsum("tbmp,mn,tbnp->tb", tt, Gi, tt) if Gi.ndim == 2
                      else np.einsum("tbmp,bmn,tbnp->tb", tt, Gi, tt))
            V = Ve + Vw
            Q = getattr(controller, "Q", None)
            if isinstance(Q, torch.Tensor):
                Qn = Q.detach().cpu().numpy()
            else:  # −(A_mᵀP + P A_m)
                Am = getattr(controller, "A_c", getattr(controller, "A_m", None))
                Qn = None if Am is None else -(Am.detach().cpu().numpy().T @ Pn + Pn @ Am.detach().cpu().numpy())
            out["V"] = V
            out["V_dot"] = np.gradient(V, traj.t, axis=0)
            if Qn is not None:
                out["V_dot_bound"] = -(np.einsum("tbi,ij,tbj->tb", e, Qn, e) if Qn.ndim == 2
                                       else np.einsum("tbi,bij,tbj->tb", e, Qn, e))
    return out


def health_metrics(health: Dict[str, np.ndarray], t_start: float = 0.0) -> Dict[str, list]:
    """Per-member scalars of :func:`adaptation_health` for ``metrics.json``.

    ``weight_norm_max``; ``proj_margin_min``; ``excitation_min`` and ``excitation_final``
    (λ_min of the window Gram, smallest over the run and at its end); ``stack_sigma_min_final``
    (σ_min of a concurrent-learning stack at the end); ``V_e_max`` and
    ``V_e_final``; with Θ* known, ``lyapunov_V_increase_max`` (largest rise of V between
    samples, ≤ 0 up to integration error for the gradient law) and
    ``lyapunov_Vdot_excess_max`` (largest ``V̇ − (−eᵀQe)``).
    """
    t = health["t"]
    sel = t >= t_start
    m: Dict[str, list] = {}

    def put(name, arr, fn):
        if arr is not None and arr.size:
            m[name] = np.asarray(fn(arr), dtype=float).tolist()

    put("weight_norm_max", health.get("weight_norm"), lambda a: np.nanmax(a[sel], 0))
    put("proj_margin_min", health.get("proj_margin"), lambda a: np.nanmin(a[sel], 0))
    if "excitation" in health and health["excitation"].size:
        put("excitation_min", health["excitation"], lambda a: np.nanmin(a, 0))
        put("excitation_final", health["excitation"], lambda a: a[-1])
    put("stack_sigma_min_final", health.get("stack_sigma_min"), lambda a: a[-1])
    put("V_e_max", health.get("V_e"), lambda a: np.nanmax(a[sel], 0))
    put("V_e_final", health.get("V_e"), lambda a: a[-1])
    if "V" in health and health["V"].shape[0] > 1:
        put("lyapunov_V_increase_max", health["V"], lambda a: np.nanmax(np.diff(a[sel], axis=0), 0))
        if "V_dot_bound" in health:
            ex = health["V_dot"] - health["V_dot_bound"]
            put("lyapunov_Vdot_excess_max", ex, lambda a: np.nanmax(a[sel][1:-1], 0) if sel.sum() > 2
                else np.nanmax(a, 0))
    return m
