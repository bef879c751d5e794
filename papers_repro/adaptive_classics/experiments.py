"""The experiments behind the adaptive_classics claims (each returns plain numbers, JSON-ready).

Every experiment is one batched run (or one batched delay-margin bisection) of a config in this
folder; quick mode shortens the runs (coarser step, shorter horizon), full mode runs them as
written.  Parameter errors are Frobenius norms ‖Θ̂ − Θ*‖ at the end of the run.
"""
from __future__ import annotations

import copy
import os
from typing import Dict, Optional

import numpy as np
import torch
import yaml

from neuroadapt.analysis.health import adaptation_health
from neuroadapt.analysis.margins import Divergence, delay_margin_bisection
from neuroadapt.analysis.metrics import hf_fraction
from neuroadapt.config import build

HERE = os.path.dirname(os.path.abspath(__file__))


def config(name: str, **sim) -> dict:
    """The config ``<name>.yaml`` of this folder, with ``sim`` keys overridden."""
    with open(os.path.join(HERE, f"{name}.yaml"), encoding="utf-8") as fh:
        cfg = yaml.safe_load(fh)
    cfg["sim"].update(sim)
    return cfg


def _simulate(cfg: dict, progress: bool = False):
    """Build and run a config on the eager engine (the runs are short, or batched bisection rounds of
    changing batch size, where a compilation per shape would cost more than it saves)."""
    loop, skw = build(cfg)
    skw["compile"] = False
    return loop, loop.simulate(progress=progress, **skw)


# ---------------------------------------------------------------------------- adaptive gains
def gains_convergence(quick: bool, progress: bool = False) -> dict:
    """Adaptive-gain MRAC from zero gains on the unstable linear plant of ``gains.yaml``."""
    cfg = config("gains", **({"T": 30.0, "dt": 0.01, "record_every": 20} if quick else {}))
    loop, res = _simulate(cfg, progress=progress)
    pl = loop.plant
    W_star = loop.controller.ideal_weights(pl.A, pl.B, [pl.lam])
    tr = res.trajectory
    W = tr["ctrl.Theta"][:, 0, :, 0]
    rel = np.linalg.norm(W - W_star.numpy()[:, 0], axis=1) / float(W_star.norm())
    return {"T": cfg["sim"]["T"], "dt": cfg["sim"]["dt"], "Gamma": cfg["law"]["Gamma"],
            "W_final": W[-1].tolist(), "W_star": W_star[:, 0].tolist(), "rel_error_final": float(rel[-1]),
            "rel_error_t": {f"{t:g}": float(rel[np.searchsorted(tr.t, t)]) for t in (5, 10, 20, 30, 60) if t <= tr.t[-1]},
            "rms_error_final": res.metrics()["rms_error_final"][0], "t": tr.t.tolist(), "rel_error": rel.tolist()}


# ---------------------------------------------------------------------------- concurrent learning
def concurrent_learning(quick: bool, progress: bool = False) -> dict:
    """CL against the gradient law alone (members 0 and 1 of one batch), ``cl1.yaml``."""
    cfg = config("cl1", **({"T": 10.0, "dt": 0.01, "record_every": 10} if quick else {}))
    loop, res = _simulate(cfg, progress=progress)
    tr = res.trajectory
    W = loop.plant.W_true.numpy()
    err = np.linalg.norm((tr["ctrl.Theta"] - W).reshape(len(tr.t), 2, -1), axis=2)  # (N, 2)
    health = adaptation_health(res, loop.controller)
    sig = health["stack_sigma_min"][:, 1]
    times = [t for t in (1, 2, 4, 6, 10, 20, 30, 40, 60) if t <= tr.t[-1]]
    idx = [int(np.searchsorted(tr.t, t)) for t in times]
    exc = health.get("excitation")
    return {"T": cfg["sim"]["T"], "dt": cfg["sim"]["dt"], "Gamma": cfg["law"]["Gamma"],
            "cl_weight": cfg["law"]["terms"][1]["weight"], "stack_size": cfg["controller"]["stack_size"],
            "err_gradient_final": float(err[-1, 0]), "err_cl_final": float(err[-1, 1]),
            "err_t": {f"{t:g}": [float(err[i, 0]), float(err[i, 1])] for t, i in zip(times, idx)},
            "stack_sigma_min_t": {f"{t:g}": float(sig[i]) for t, i in zip(times, idx)},
            "stack_sigma_min_final": float(sig[-1]), "stack_filled": float(res.final_state["ctrl.mask"][1].sum()),
            "window_excitation_final": None if exc is None or not exc.size else float(exc[-1, 1]),
            "rms_error": res.metrics()["rms_error"], "t": tr.t.tolist(), "err": err.tolist(), "sigma_min": sig.tolist()}


# ---------------------------------------------------------------------------- L1
def l1_sweep(quick: bool, progress: bool = False, with_mrac: Optional[bool] = None) -> dict:
    """sup‖x̂ − x‖ and the high-frequency content of u over the Γ members of ``l1_sweep.yaml``;
    the same batch under standard MRAC (full mode) for the contrast."""
    with_mrac = (not quick) if with_mrac is None else with_mrac
    cfg = config("l1_sweep", **({"T": 2.0, "dt": 0.002} if quick else {}))
    G = np.asarray(cfg["law"]["Gamma"], dtype=float)
    wc = float(cfg["controller"]["bandwidth"])
    loop, res = _simulate(cfg, progress=progress)
    tr = res.trajectory
    sup = np.linalg.norm(tr["x_tilde"], axis=2).max(0)
    slope = float(np.polyfit(np.log10(G), np.log10(sup), 1)[0])
    t_hf = min(1.0, 0.25 * tr.t[-1])
    out = {"T": cfg["sim"]["T"], "dt": cfg["sim"]["dt"], "Gamma": G.tolist(), "bandwidth": wc,
           "sup_x_tilde": sup.tolist(), "slope": slope, "hf_cutoff": 2 * wc, "hf_t_start": t_hf,
           "hf_l1": hf_fraction(tr["u"], tr.sample_period, 2 * wc, t_hf).tolist(),
           "rms_error_l1": res.metrics()["rms_error"]}
    if with_mrac:
        cm = copy.deepcopy(cfg)
        cm["controller"] = {"type": "mrac"}
        cm["law"].pop("projection")
        _, rm = _simulate(cm, progress=progress)
        trm = rm.trajectory
        out["hf_mrac"] = hf_fraction(trm["u"], trm.sample_period, 2 * wc, t_hf).tolist()
        out["rms_error_mrac"] = rm.metrics()["rms_error"]
        out["mrac_diverged"] = [bool(v) for v in rm.diverged]
    return out


def delay_margins(cfg: dict, Gammas, tau_max: float = 0.4, rounds: int = 2, first_probes: int = 8,
                  probes: int = 3, bound: float = 5.0, keep_zero_delay: bool = False, W_star=None,
                  progress: bool = False) -> dict:
    """Time-delay margins over the Γ values (one configuration each) by the batched bisection.

    Unstable: ``|x|`` above ``bound`` within the run, or the loop's divergence guard fired.
    With ``keep_zero_delay`` the metrics of the zero-delay members (the undelayed runs) are returned too,
    the parameter error against ``W_star`` (the plant's ``W_true`` by default).
    """
    G = np.asarray(Gammas, dtype=float)
    dt = float(cfg["sim"]["dt"])
    zero: Dict[int, dict] = {}

    def run(idx, delays):
        c = copy.deepcopy(cfg)
        c["law"]["Gamma"] = G[idx].tolist()
        c["sim"]["delay"] = delays.tolist()
        c["sim"]["batch"] = len(idx)
        loop, res = _simulate(c)
        if keep_zero_delay and (delays == 0).any():
            zero.update(_zero_delay_metrics(loop, res, idx, delays, W_star))
        return res

    dm = delay_margin_bisection(run, len(G), Divergence(bound), tau_max=tau_max, dt=dt, rounds=rounds,
                                first_probes=first_probes, probes=probes, progress=progress)
    out = {"Gamma": G.tolist(), "tau_max": tau_max, "lo": dm.lo[:, 0].tolist(), "hi": [float(v) for v in dm.hi[:, 0]],
           "runs": dm.runs, "members": dm.members, "wall_s": dm.wall_time, "criterion": f"|x| > {bound:g} or non-finite"}
    if keep_zero_delay:
        out["zero_delay"] = [zero.get(i) for i in range(len(G))]
    return out


def _zero_delay_metrics(loop, res, idx, delays, W_star=None) -> Dict[int, dict]:
    """RMS error, HF fraction of u (above 40 rad/s after 1 s) and parameter error of the undelayed members."""
    m = res.metrics()
    tr = res.trajectory
    hf = hf_fraction(tr["u"], tr.sample_period, 40.0, min(1.0, 0.25 * tr.t[-1]))
    W_star = loop.plant.W_true if W_star is None else torch.as_tensor(W_star, dtype=torch.float64)
    th = res.final_state["ctrl.Theta"]
    perr = (th - W_star).flatten(1).norm(dim=1)
    out = {}
    for b in np.flatnonzero(delays == 0):
        out[int(idx[b])] = {"rms_error": m["rms_error"][b], "hf_u_40": float(hf[b]), "param_error": float(perr[b]),
                            "diverged": bool(res.diverged[b])}
    return out


def l1_margins(progress: bool = False) -> dict:
    """Delay margins of L1 and MRAC over the Γ of ``l1_sweep.yaml`` (8-s runs at 1 ms)."""
    cfg = config("l1_sweep", T=8.0)
    cm = copy.deepcopy(cfg)
    cm["controller"] = {"type": "mrac"}
    cm["law"].pop("projection")
    G = cfg["law"]["Gamma"]
    return {"l1": delay_margins(cfg, G, progress=progress), "mrac": delay_margins(cm, G, progress=progress)}


def without_series(d: dict) -> dict:
    """An experiment's result without its time series (those are drawn in the figures)."""
    return {k: v for k, v in d.items() if k not in ("t", "err", "sigma_min", "rel_error")}
