"""Reproduction of Ordóñez & Passino (2001), MIMO direct adaptive fuzzy/neural control (sheet §5 claims).

``run(quick, out_dir, progress) -> list[Claim]``; ids F1–F3, S1–S4, M1–M2, R1–R4 of
ordonez_passino_mimo_fuzzy.md §5, plus INFO rows (network comparison on the robot).  The seed
reports no numbers: every threshold is the sheet's, set from its own simulations of the proposed
examples (§3).  The sheet writes ``e = r − y``; neuroadapt's ``e = y − r`` is its negative, which
changes no RMS or max value below.

Batching: the ablations of one plant (full, without ``U_s``, without learning, other ``Q``) are the
members of one batched run, switched per member by the controller's ``use_Us``/``learn`` masks and
a per-member adaptation gain.

Step: RK4 with ``dt = DT`` (5 ms), chosen by a convergence check (claim R4 and the REPORT): halving
it changes the robot's and the SISO example's RMS errors by well under 1 %.
"""
from __future__ import annotations

import math
import os
import time
from typing import Dict, List, Optional

import numpy as np
import torch

from ..approximators import GaussianRBF, MLP, FuzzyBasis, TakagiSugeno
from ..controllers.direct_adaptive_fuzzy import (DirectAdaptiveFuzzy, FeedbackLinearization, ProductFeatures,
                                                  spooner_passino)
from ..controllers.robot_baselines import ComputedTorque, JointPD
from ..plants.mimo_examples import MimoToy, SisoNormalForm
from ..plants.two_link_robot import TwoLinkRobot
from ..reference.analytic import AnalyticSines
from ..sim.loop import ClosedLoop
from . import Claim, verdict

DT = 5e-3

# ---------------------------------------------------------------------------- builders (sheet §3, proposed)


def siso_network() -> TakagiSugeno:
    """§3.1: premises (x1, x2) on {−2..2}², σ = 0.7, consequents [1, x1, x2, ν] (100 parameters); input [x, ν]."""
    prem = FuzzyBasis.grid([-2.0, -2.0], [2.0, 2.0], 5, width=0.7, inputs=[0, 1], n_inputs=3)
    return TakagiSugeno(prem, z="linear", z_inputs=[0, 1, 2], n_inputs=3)


def siso_loop(use_Us=True, learn=True, Q=20.0, x0=None) -> ClosedLoop:
    ctrl = spooner_passino(siso_network(), Q=Q, D=0.2, epsilon=0.02, lam=2.0, eta=2.0, beta0=0.5,
                           B_beta=lambda x: 0.5 * x[:, 1].abs(), use_Us=use_Us, learn=learn)
    return ClosedLoop(SisoNormalForm(x0=x0), ctrl, reference=AnalyticSines(1.0, 1.0))


def _mimo_z(w):
    x2, x3, x4, n1, n2 = w[:, 1], w[:, 2], w[:, 3], w[:, 4], w[:, 5]
    return torch.stack([n1, n2, x2, x4, x3 * x4, x4 * x4.abs()], 1)


def mimo_network() -> TakagiSugeno:
    """§3.2: premises (x1, x3), 5×5 grid on [−2, 2]², σ = 0.7; z = [1, ν1, ν2, x2, x4, x3x4, x4|x4|]."""
    prem = FuzzyBasis.grid([-2.0, -2.0], [2.0, 2.0], 5, width=0.7, inputs=[0, 2], n_inputs=6)
    return TakagiSugeno(prem, z=_mimo_z, n_z=6, n_inputs=6)


def mimo_loop(use_Us=True, learn=True) -> ClosedLoop:
    ctrl = DirectAdaptiveFuzzy(mimo_network(), Q=20.0, D=0.2, epsilon=0.02, lam=2.0, eta=2.0, b_d="plant",
                               use_Us=use_Us, learn=learn)
    return ClosedLoop(MimoToy(), ctrl, reference=AnalyticSines([1.0, 1.0], [1.0, 0.5], [0.0, math.pi / 2]))


def robot_reference() -> AnalyticSines:
    """``q_d1 = sin t``, ``q_d2 = 0.5 cos t`` (rad)."""
    return AnalyticSines([1.0, 0.5], [1.0, 1.0], [0.0, math.pi / 2])


def _robot_z(w):
    qd1, qd2, n1, n2 = w[:, 1], w[:, 3], w[:, 4], w[:, 5]
    return torch.stack([n1, n2, qd1, qd2, qd1 * qd1, qd1 * qd2, qd2 * qd2], 1)


def robot_network(kind: str = "ts"):
    """Adaptive element for the robot (input ``[q1, q̇1, q2, q̇2, ν1, ν2]``), consequents
    ``z = [1, ν1, ν2, q̇1, q̇2, q̇1², q̇1q̇2, q̇2²]`` on a basis of ``(q1, q2)``:

    * ``ts``: T–S, 5×5 Gaussian memberships on [−1.5, 1.5]², σ = 0.6 (sheet §3.3): 200 weights per joint;
    * ``rbf``: the same 25 Gaussians un-normalised plus a bias feature (26 × 8 = 208 per joint);
    * ``mlp``: one tanh hidden layer of 25 units on ``(q1, q2)`` (input bias, fixed random weights in
      [−1, 1], seed 0) plus a bias unit, outer layer adapted (26 × 8 = 208 per joint).
    """
    if kind == "ts":
        prem = FuzzyBasis.grid([-1.5, -1.5], [1.5, 1.5], 5, width=0.6, inputs=[0, 2], n_inputs=6)
        return TakagiSugeno(prem, z=_robot_z, n_z=7, n_inputs=6)
    if kind == "rbf":
        basis = GaussianRBF.grid([-1.5, -1.5], [1.5, 1.5], 5, width=0.6, bias=True)
    elif kind == "mlp":
        basis = MLP(2, hidden=25, activation="tanh", init_scale=1.0, seed=0)
    else:
        raise ValueError(kind)
    return ProductFeatures(basis, [0, 2], _robot_z, 7, 6)


def robot_loop(kind: str = "ts", Q=100.0, use_Us=True, learn=True, lam=3.0, eta=3.0) -> ClosedLoop:
    ctrl = DirectAdaptiveFuzzy(robot_network(kind), Q=Q, D=1.0, epsilon=0.02, lam=lam, eta=eta, b_d="plant",
                               use_Us=use_Us, learn=learn)
    return ClosedLoop(TwoLinkRobot(), ctrl, reference=robot_reference())


def robot_baseline_loop(which: str) -> ClosedLoop:
    ctrl = JointPD(50.0, 15.0) if which == "pd" else ComputedTorque(9.0, 6.0)
    return ClosedLoop(TwoLinkRobot(), ctrl, reference=robot_reference())


# ---------------------------------------------------------------------------- measurements
def window_rms(res, lo: float, hi: float, name: str = "e") -> np.ndarray:
    """RMS per member and channel of a recorded signal over ``[lo, hi]`` s: ``(B, p)``."""
    t = res.trajectory.t
    m = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    return np.sqrt((res.trajectory[name][m] ** 2).mean(0))


def window_max(res, lo: float, hi: float, name: str = "e") -> np.ndarray:
    t = res.trajectory.t
    m = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    return np.abs(res.trajectory[name][m]).max(0)


def theta_norm(res, at: float) -> np.ndarray:
    t = res.trajectory.t
    i = int(np.argmin(np.abs(t - at)))
    return res.trajectory["ctrl.Theta.norm"][i]
