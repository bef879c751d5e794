"""Item 6: seven adaptive controllers on wing rock over Γ ∈ 10⁰…10⁴, one batched bisection each.

Every method sees the same loop: wing rock from x(0) = [1, 0], the reference model ω_n = 1,
ζ = 0.707, r(t) = sin 0.5t + 0.5 sin 1.3t, the exact regressor (the six functions of W*), RK4.
For each method the Γ values are the configurations of one
:func:`~neuroadapt.analysis.margins.delay_margin_bisection`; its zero-delay members are the
undelayed runs that give the RMS error, the high-frequency content of ``u`` and the parameter
error, so one method costs the bisection's runs only.

Methods (the shipped configs' settings, gains and regressor aside):

``mrac``        gradient law, ``u = −K_x x + K_r r − Θ̂ᵀφ``
``mrac_gains``  adaptive-gain MRAC: ``K̂_x``, ``K̂_r`` adapted from the nominal design and ``Θ̂`` over the
                nonlinear terms ``[1, |x1|x2, |x2|x2, x1³]`` (the linear ones are the gains'), so
                ``[K_x*; K_r*; Θ*]`` is unique
``sigma``       gradient + σ-modification, σ = 0.01
``emod``        gradient + e-modification, μ = 1
``ocm``         gradient + optimal control modification, ν = 0.05
``cl``          gradient + concurrent learning (weight 3, 12-point stack, τ = 0.05 s)
``l1``          L1: predictor, projection onto ‖Θ̂‖ ≤ 5, C(s) = 20/(s + 20)
"""
from __future__ import annotations

import copy
import time
from typing import Dict, Optional

import numpy as np

from .experiments import delay_margins

GAMMAS = [1.0, 10.0, 100.0, 1000.0, 10000.0]
OMEGA_N, ZETA = 1.0, 0.707
W_TRUE = [0.8, 0.2314, 0.6918, -0.6245, 0.0095, 0.0214]

BASE = {
    "plant": {"type": "wing_rock", "x0": [1.0, 0.0]},
    "network": {"type": "plant_regressor"},
    "reference": {"type": "sum_of_sines", "amplitudes": [1.0, 0.5], "omegas": [0.5, 1.3]},
    "ref_model": {"type": "second_order", "omega_n": OMEGA_N, "zeta": ZETA},
}


def _grad(*extra, **law):
    return dict({"Gamma": 1.0, "terms": [{"type": "gradient"}, *extra]}, **law)


METHODS: Dict[str, dict] = {
    "mrac": {"law": _grad(), "controller": {"type": "mrac"}},
    "mrac_gains": {"law": _grad(), "controller": {"type": "mrac_gains"},
                   "network": {"type": "known_regressor", "fn": "papers_repro.adaptive_classics.plants:wing_rock_nonlinear",
                               "n_inputs": 2, "n_features": 4}},
    "sigma": {"law": _grad({"type": "sigma", "sigma": 0.01}), "controller": {"type": "mrac"}},
    "emod": {"law": _grad({"type": "emod", "mu": 1.0}), "controller": {"type": "mrac"}},
    "ocm": {"law": _grad({"type": "ocm", "nu": 0.05}), "controller": {"type": "mrac"}},
    "cl": {"law": _grad({"type": "concurrent_learning", "weight": 3.0}),
           "controller": {"type": "cl_mrac", "stack_size": 12, "tau": 0.05, "sample_period": 0.05}},
    "l1": {"law": _grad(projection={"type": "norm_ball", "radius": 5.0}),
           "controller": {"type": "l1", "bandwidth": 20.0}},
}


def method_config(name: str, T: float, dt: float) -> dict:
    cfg = copy.deepcopy(BASE)
    cfg.update(copy.deepcopy(METHODS[name]))
    cfg["sim"] = {"T": T, "dt": dt}
    return cfg


def ideal_weights(name: str) -> Optional[np.ndarray]:
    """Θ* of a method's adapted weights (None: the plant's W_true)."""
    if name != "mrac_gains":
        return None
    w2 = OMEGA_N ** 2
    Kx = [-w2 - W_TRUE[1], -2 * ZETA * OMEGA_N - W_TRUE[2]]  # u = K̂_xᵀx must also cancel Δ's linear terms
    return np.array(Kx + [w2] + [W_TRUE[0], W_TRUE[3], W_TRUE[4], W_TRUE[5]]).reshape(-1, 1)


def run_comparison(T: float = 6.0, dt: float = 1e-3, gammas=GAMMAS, methods=None, progress: bool = False) -> dict:
    """The table of item 6: per method and Γ, RMS error, HF fraction of u, delay margin, parameter error."""
    out = {"T": T, "dt": dt, "Gamma": list(gammas), "methods": {}}
    for name in (methods or METHODS):
        tic = time.perf_counter()
        cfg = method_config(name, T, dt)
        dm = delay_margins(cfg, gammas, keep_zero_delay=True, W_star=ideal_weights(name), progress=progress)
        dm["wall_s"] = time.perf_counter() - tic
        out["methods"][name] = dm
        if progress:
            print(f"  comparison {name}: {dm['wall_s']:.0f} s", flush=True)
    return out


def table(comp: dict) -> str:
    """Markdown table of :func:`run_comparison`'s result."""
    rows = ["| method | Γ | RMS error | HF fraction of u (> 40 rad/s) | delay margin (s) | parameter error |",
            "|---|---:|---:|---:|---:|---:|"]
    for name, dm in comp["methods"].items():
        for i, g in enumerate(comp["Gamma"]):
            z = dm["zero_delay"][i] or {}
            hi = dm["hi"][i]
            if z.get("diverged"):
                rows.append(f"| {name} | {g:g} | diverged | — | 0 | — |")
                continue
            tdm = f"{dm['lo'][i]:.3f}–{hi:.3f}" if np.isfinite(hi) else f"≥ {dm['lo'][i]:.3f}"
            rows.append(f"| {name} | {g:g} | {z.get('rms_error', float('nan')):.4f} | {z.get('hf_u_40', float('nan')):.3f} "
                        f"| {tdm} | {z.get('param_error', float('nan')):.3f} |")
    return "\n".join(rows)
