"""Run metrics.

Error metrics are accumulated by the loop at every integration step (so the recording
decimation never changes them); spectral metrics use the recorded signals.

Keys (each a list with one value per batch member):

``rms_error``        √ mean over steps k = 1..N of ‖e_k‖² (full error vector, e = x − x_m)
``max_error``        max over steps of ‖e_k‖
``rms_error_final``, ``max_error_final``   the same over the final window (default last 20 %)
``control_rms``      √ mean of ‖u_k‖² (command reaching the actuators, per step)
``max_control``      max |u|
``tv_u``             total variation of u per second, Σ_k ‖u_k − u_{k−1}‖₁ / T
``hf_fraction_u``, ``hf_fraction_uad``   fraction of the mean-removed variance above ω_c (FFT)
``weight_norm_final``  Frobenius norm of the adapted weights at the end (``ctrl.Theta``, or ``ctrl.W`` and
                       ``ctrl.V*`` together for an all-layer MLP)
``diverged``, ``diverged_time``, ``diverged_reason``
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ..errors import ConfigError


#: Adapted weight states of a controller that the weight-norm metrics cover (Θ, or W and V of an MLP).
WEIGHT_NAMES = ("ctrl.Theta", "ctrl.W", "ctrl.V", "ctrl.V1", "ctrl.V2")


def hf_fraction(signal: np.ndarray, sample_period: float, cutoff: float = 10.0, t_start: float = 0.0) -> np.ndarray:
    """Fraction of the (mean-removed) variance of ``signal`` above ``cutoff`` rad/s.

    Parameters
    ----------
    signal : (N, B) or (N, B, k)
        Uniformly sampled signal; channels are summed.
    sample_period : float
        Seconds between samples; the Nyquist rate π / sample_period must exceed ``cutoff``.
    cutoff : float
        ω_c in rad/s.
    t_start : float
        Ignore samples before this time (s).

    Returns
    -------
    (B,) array in [0, 1]; 0 for a constant signal.
    """
    nyq = math.pi / sample_period
    if cutoff >= nyq:
        raise ConfigError("metrics.hf_cutoff", f"ω_c = {cutoff} rad/s is not resolved by the recording "
                                               f"(Nyquist {nyq:.4g} rad/s at {sample_period:g} s); record more often")
    x = np.asarray(signal, dtype=float)
    i0 = int(round(t_start / sample_period))
    x = x[i0:]
    if x.ndim == 2:
        x = x[:, :, None]
    x = x - x.mean(axis=0, keepdims=True)
    X = np.fft.rfft(x, axis=0)
    w = 2 * np.pi * np.fft.rfftfreq(x.shape[0], d=sample_period)
    pw = np.abs(X) ** 2
    pw[1:] *= 2.0  # one-sided
    tot = pw.sum(axis=(0, 2))
    hi = pw[w > cutoff].sum(axis=(0, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(tot > 0, hi / np.where(tot > 0, tot, 1.0), 0.0)


def compute_metrics(result, hf_cutoff: float = 10.0, weight_name: Optional[str] = None,
                    hf_t_start: float = 0.0) -> dict:
    """Metrics of a :class:`~neuroadapt.sim.SimResult` (see the module docstring).

    ``hf_cutoff`` is ω_c in rad/s; ``hf_t_start`` (s) excludes an initial transient from the
    high-frequency fractions (the error metrics always cover the whole run).
    """
    a = result.accum
    B = len(result.diverged)
    out = {}
    if bool(a["has_e"]):
        n = np.maximum(a["n"], 1)
        nf = np.maximum(a["n_final"], 1)
        out["rms_error"] = np.sqrt(a["sum_e2"] / n)
        out["max_error"] = a["max_e"]
        out["rms_error_final"] = np.where(a["n_final"] > 0, np.sqrt(a["sum_e2_final"] / nf), np.nan)
        out["max_error_final"] = np.where(a["n_final"] > 0, a["max_e_final"], np.nan)
    nu = np.maximum(a["n_u"], 1)
    out["control_rms"] = np.sqrt(a["sum_u2"] / nu)
    out["max_control"] = a["max_u"]
    steps = np.maximum(a["n_u"], 1)
    out["tv_u"] = a["tv_u"] / (steps * float(a["dt"]))
    traj = result.trajectory
    Ts = traj.sample_period
    if "u" in traj and traj.t.size > 8:
        out["hf_fraction_u"] = hf_fraction(traj["u_cmd"] if "u_cmd" in traj else traj["u"], Ts, hf_cutoff,
                                               hf_t_start)
    if "u_ad" in traj and traj.t.size > 8:
        out["hf_fraction_uad"] = hf_fraction(traj["u_ad"], Ts, hf_cutoff, hf_t_start)
    names = [weight_name] if weight_name else [k for k in WEIGHT_NAMES if k in result.final_state]
    names = [k for k in names if k in result.final_state]
    if names:
        # Frobenius norm over every adapted weight tensor of the controller (Θ, or W and V of an MLP)
        sq = sum((result.final_state[k].reshape(B, -1).cpu().numpy() ** 2).sum(1) for k in names)
        out["weight_norm_final"] = np.sqrt(sq)
    out["diverged"] = np.asarray(result.diverged, dtype=bool)
    out["diverged_time"] = np.asarray(result.diverged_time, dtype=float)
    out["diverged_reason"] = list(result.diverged_reason)
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in out.items()}
