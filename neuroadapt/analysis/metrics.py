"""Run metrics.

Error metrics are accumulated by the loop at every integration step (so the recording
decimation never changes them); spectral metrics use the recorded signals.

Keys (each a list with one value per batch member):

``rms_error``        √ mean over steps k = 1..N of ‖e_k‖² (full error vector, e = x − x_m of the *plant's* state:
                     with an observer in the loop the controller's e = x̂ − x_m is corrected by x − x̂)
``max_error``        max over steps of ‖e_k‖
``rms_error_final``, ``max_error_final``   the same over the final window (default last 20 %)
``control_rms``      √ mean of ‖u_k‖² (command reaching the actuators, per step)
``max_control``      max |u|
``tv_u``             total variation of u per second, Σ_k ‖u_k − u_{k−1}‖₁ / T
``hf_fraction_u``, ``hf_fraction_uad``   fraction of the mean-removed variance above ω_c (FFT)
``rms_estimation_error``, ``max_estimation_error`` and their ``_final`` versions: the same of x̂ − x, when an
                     observer estimates the plant state
``weight_norm_final``  Frobenius norm of the adapted weights at the end (``ctrl.Theta``, or ``ctrl.W`` and
                       ``ctrl.V*`` together for an all-layer MLP)
``diverged``, ``diverged_time``, ``diverged_reason``

A member that diverges is measured up to its divergence: its metrics cover the steps before it was
frozen, and a member with no step to measure (one that diverged at the first step) reports ``nan``
(``null`` in ``metrics.json``), never 0.  ``hf_fraction_*`` is ``nan`` when the record is shorter than two
periods of the cutoff (the spectrum cannot separate it); ``result.info["notes"]`` says so.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ..errors import ConfigError
from ..sim.metrics import WEIGHT_NAMES  # noqa: E402,F401 - re-exported: the weights the metrics cover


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
    high-frequency fractions (the error metrics always cover the whole run).  The definitions live in
    one place, :data:`neuroadapt.sim.metrics.METRICS`.
    """
    from ..sim.metrics import METRICS

    return METRICS.finalize(result, hf_cutoff=hf_cutoff, weight_name=weight_name, hf_t_start=hf_t_start)
