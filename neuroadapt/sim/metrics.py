"""The run metrics' one definition: accumulator names, the per-step update, the final values.

:data:`METRICS` (a :class:`MetricsContract`) is read by everything that knows a metric: the step
program updates its accumulators at every integration step (the same arithmetic in the eager and the
compiled engine), :func:`neuroadapt.analysis.compute_metrics` turns them into the metrics of a
:class:`~neuroadapt.sim.SimResult`, ``metrics.json`` holds those, and the ``neuroadapt run`` table shows
:attr:`MetricsContract.table`.  A new metric is added here, once.

Definitions (one value per member; see :mod:`neuroadapt.analysis.metrics` for the list):

* errors — over steps ``k = 1..N`` while the member is alive: ``rms_<name> = √(Σ‖e_k‖² / n)``,
  ``max_<name> = max ‖e_k‖`` and the same over the final window; ``nan`` when no step was measured.
  ``error`` is the tracking error of the plant's state (:attr:`RunPlan.track`), ``estimation_error``
  the observer's ``x̂ − x``;
* control — over every step while alive: ``control_rms``, ``max_control``, ``tv_u`` (total variation
  per second);
* from the record: ``hf_fraction_u``, ``hf_fraction_uad``; from the final state ``weight_norm_final``;
  ``diverged``, ``diverged_time``, ``diverged_reason``.
"""
from __future__ import annotations

import math
from typing import Dict, Optional

import numpy as np
import torch

Tensor = torch.Tensor

#: Adapted weight states of a controller that the weight-norm metric covers (Θ, or W and V of an MLP).
WEIGHT_NAMES = ("ctrl.Theta", "ctrl.W", "ctrl.V", "ctrl.V1", "ctrl.V2")


def where(cond, a, b):
    """``torch.where`` that also takes a Python bool (eager engine: a static branch)."""
    if isinstance(cond, bool):
        return a if cond else b
    return torch.where(cond, a, b)


def both(a, b):
    """``a and b`` for Python bools and bool tensors alike."""
    if isinstance(a, bool) and isinstance(b, bool):
        return a and b
    if isinstance(a, bool):
        return b if a else False
    if isinstance(b, bool):
        return a if b else False
    return a & b


class MetricsContract:
    """Names, per-step update and final values of the run metrics (module docstring)."""

    #: (metric stem, accumulator stem) of the error metrics
    errors = (("error", "e"), ("estimation_error", "ee"))
    #: accumulators the loop carries, one ``(B,)`` tensor each
    accumulators = ("sum_e2", "max_e", "sum_e2_final", "max_e_final", "n", "n_final", "sum_u2", "max_u", "tv_u",
                    "n_u", "sum_ee2", "max_ee", "sum_ee2_final", "max_ee_final")
    #: columns of the ``neuroadapt run`` summary table, in order
    table = ("rms_error", "max_error", "rms_error_final", "rms_estimation_error", "control_rms", "hf_fraction_u",
             "tv_u", "weight_norm_final")

    # ------------------------------------------------------------------ per step
    def update(self, acc: Dict[str, Tensor], k, sig, u_applied, mask, u_prev, plan, k_final=None):
        """Add step ``k`` to the accumulators ``acc`` (in place); returns the new ``u_prev``.

        ``plan`` is the run's :class:`~neuroadapt.sim.engine.RunPlan`; ``k_final`` (B,) the first step
        of the final window as a tensor (traced step), ``None`` to take ``plan.k_final``.
        """
        B = plan.B
        m = mask.to(plan.dtype)
        g1 = k >= 1
        gf = both(g1, k >= (plan.k_final if k_final is None else k_final))
        if plan.has_e:
            e = sig["e"] if plan.track == "e" else sig["e"] + (sig["x"] - sig["xhat"])
            self._error(acc, "e", e.reshape(B, -1).pow(2).sum(1), g1, gf, m, mask)
        if plan.has_est:
            self._error(acc, "ee", (sig["xhat"] - sig["x"]).reshape(B, -1).pow(2).sum(1), g1, gf, m, mask)
        if plan.has_e or plan.has_est:
            acc["n"] = where(g1, acc["n"] + m, acc["n"])
            acc["n_final"] = where(gf, acc["n_final"] + m, acc["n_final"])
        if u_applied is None:
            return u_prev
        uu = u_applied.reshape(B, -1)
        acc["sum_u2"] = acc["sum_u2"] + m * uu.pow(2).sum(1)
        acc["max_u"] = torch.where(mask, torch.maximum(acc["max_u"], uu.abs().amax(1)), acc["max_u"])
        acc["n_u"] = acc["n_u"] + m
        acc["tv_u"] = where(g1, acc["tv_u"] + m * (uu - u_prev).abs().sum(1), acc["tv_u"])
        return uu

    @staticmethod
    def _error(acc, name: str, e2, g1, gf, m, mask) -> None:
        """Sum of ``‖e‖²`` and max of ``‖e‖`` over steps ``k >= 1`` and over the final window."""
        en = e2.sqrt()
        s, mx = f"sum_{name}2", f"max_{name}"
        acc[s] = where(g1, acc[s] + m * e2, acc[s])
        acc[mx] = where(g1, torch.where(mask, torch.maximum(acc[mx], en), acc[mx]), acc[mx])
        acc[s + "_final"] = where(gf, acc[s + "_final"] + m * e2, acc[s + "_final"])
        acc[mx + "_final"] = where(gf, torch.where(mask, torch.maximum(acc[mx + "_final"], en),
                                                   acc[mx + "_final"]), acc[mx + "_final"])

    # ------------------------------------------------------------------ final values
    def finalize(self, result, hf_cutoff: float = 10.0, weight_name: Optional[str] = None,
                 hf_t_start: float = 0.0) -> dict:
        """The metrics of a :class:`~neuroadapt.sim.SimResult` (plain lists, one value per member)."""
        from ..analysis.metrics import hf_fraction

        a = result.accum
        B = len(result.diverged)
        out = {}
        n, nf = a["n"], a["n_final"]
        for name, key in self.errors:
            if not bool(a["has_e"] if key == "e" else a.get("has_est", False)):
                continue
            out[f"rms_{name}"] = np.where(n > 0, np.sqrt(a[f"sum_{key}2"] / np.maximum(n, 1)), np.nan)
            out[f"max_{name}"] = np.where(n > 0, a[f"max_{key}"], np.nan)
            out[f"rms_{name}_final"] = np.where(nf > 0, np.sqrt(a[f"sum_{key}2_final"] / np.maximum(nf, 1)), np.nan)
            out[f"max_{name}_final"] = np.where(nf > 0, a[f"max_{key}_final"], np.nan)
        nu = np.maximum(a["n_u"], 1)
        measured = a["n_u"] > 0
        out["control_rms"] = np.where(measured, np.sqrt(a["sum_u2"] / nu), np.nan)
        out["max_control"] = np.where(measured, a["max_u"], np.nan)
        out["tv_u"] = np.where(measured, a["tv_u"] / (nu * float(a["dt"])), np.nan)
        traj = result.trajectory
        Ts = traj.sample_period
        span = (traj.t.size - 1) * Ts - hf_t_start
        resolved = traj.t.size > 8 and span >= 2 * (2 * math.pi / hf_cutoff)
        notes = result.info.setdefault("notes", []) if isinstance(getattr(result, "info", None), dict) else []
        for key, sig in (("hf_fraction_u", "u_cmd" if "u_cmd" in traj else "u"), ("hf_fraction_uad", "u_ad")):
            if sig not in traj:
                continue
            if resolved:
                out[key] = hf_fraction(traj[sig], Ts, hf_cutoff, hf_t_start)
            else:
                out[key] = np.full(B, np.nan)
                note = (f"{key}: the record spans {span:.3g} s, shorter than two periods "
                        f"({4 * math.pi / hf_cutoff:.3g} s) of the cutoff {hf_cutoff:g} rad/s: not resolved (nan)")
                if note not in notes:
                    notes.append(note)
        names = [weight_name] if weight_name else list(WEIGHT_NAMES)
        names = [k for k in names if k in result.final_state]
        if names:
            # Frobenius norm over every adapted weight tensor of the controller (Θ, or W and V of an MLP)
            sq = sum((result.final_state[k].reshape(B, -1).cpu().numpy() ** 2).sum(1) for k in names)
            out["weight_norm_final"] = np.sqrt(sq)
        out["diverged"] = np.asarray(result.diverged, dtype=bool)
        out["diverged_time"] = np.asarray(result.diverged_time, dtype=float)
        out["diverged_reason"] = list(result.diverged_reason)
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in out.items()}


#: The run metrics of every run.
METRICS = MetricsContract()
