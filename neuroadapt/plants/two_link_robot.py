"""Planar two-link robot arm in a vertical plane (ordonez_passino_mimo_fuzzy.md §3.3; numbers proposed).

``M(q) q̈ + C(q, q̇) q̇ + G(q) = U`` with point masses at the link tips::

    M = [[(m1 + m2) l1² + m2 l2² + 2h cos q2,  m2 l2² + h cos q2],
         [m2 l2² + h cos q2,                   m2 l2²          ]],     h = m2 l1 l2
    C = h sin q2 [[−q̇2, −(q̇1 + q̇2)], [q̇1, 0]]        (so Ṁ − 2C is skew-symmetric)
    C q̇ = h sin q2 [−(2 q̇1 q̇2 + q̇2²), q̇1²]
    G = [(m1 + m2) g l1 cos q1 + m2 g l2 cos(q1 + q2),  m2 g l2 cos(q1 + q2)]

State ``X = (q1, q̇1, q2, q̇2)`` (rad, rad/s), input joint torques (N·m), output ``q``; relative
degree (2, 2), ``A = −M⁻¹(C q̇ + G)``, ``B = M⁻¹`` (symmetric positive definite, so the
reconstructed P3 holds with ``b_d = (1 + √2) h_max |q̇2| ≥ ‖Ṁ‖₂ = ‖d/dt B⁻¹‖₂``).

**Declared (proposed) numbers**: ``m1 = m2 = 1`` kg, ``l1 = l2 = 1`` m, ``g = 9.8`` m/s²,
``h_max = 1.5`` (a 50 % margin over ``h = 1`` for the bound ``b_d``), ``q(0) = (0.5, 0)``,
``q̇(0) = 0``.  The source's robot, its numbers and the assumption it violates are not in the seed.
"""
from __future__ import annotations

import math

import torch

from .._validate import positive
from ..registry import register
from .mimo_examples import NormalFormPlant

Tensor = torch.Tensor


@register("plant", "two_link_robot")
class TwoLinkRobot(NormalFormPlant):
    """Two-link planar robot (see the module docstring).

    Parameters
    ----------
    m1, m2 : float
        Tip masses (kg).
    l1, l2 : float
        Link lengths (m).
    g : float
        Gravity (m/s²).
    h_max : float
        (Attribute ``h_c`` holds ``h = m2 l1 l2``.)  Upper bound on ``h = m2 l1 l2`` used by :meth:`b_d` (the controller's knowledge).
    x0 : (4,) or (B, 4)
        ``(q1, q̇1, q2, q̇2)``; default ``(0.5, 0, 0, 0)``.
    """

    n_states = 4
    n_inputs = 2
    n_outputs = 2
    relative_degree = [2, 2]
    output_states = [[0, 1], [2, 3]]

    def __init__(self, m1: float = 1.0, m2: float = 1.0, l1: float = 1.0, l2: float = 1.0, g: float = 9.8,
                 h_max: float = 1.5, x0=None):
        super().__init__([0.5, 0.0, 0.0, 0.0] if x0 is None else x0)
        self.m1, self.m2 = positive(m1, "plant.m1"), positive(m2, "plant.m2")
        self.l1, self.l2 = positive(l1, "plant.l1"), positive(l2, "plant.l2")
        self.g = float(g)
        self.h_c = self.m2 * self.l1 * self.l2
        self.h_max = positive(h_max, "plant.h_max")

    # ------------------------------------------------------------------ model terms
    @staticmethod
    def split(x: Tensor):
        """``q (B, 2)``, ``q̇ (B, 2)`` from ``X = (q1, q̇1, q2, q̇2)``."""
        return x[:, [0, 2]], x[:, [1, 3]]

    def mass_matrix(self, q: Tensor) -> Tensor:
        """``M(q)``: ``(B, 2) -> (B, 2, 2)``."""
        c2 = torch.cos(q[:, 1])
        a = self.m2 * self.l2 ** 2
        m11 = (self.m1 + self.m2) * self.l1 ** 2 + a + 2 * self.h_c * c2
        m12 = a + self.h_c * c2
        m22 = torch.full_like(c2, a)
        return torch.stack([torch.stack([m11, m12], 1), torch.stack([m12, m22], 1)], 1)

    def mass_matrix_dot(self, q: Tensor, qd: Tensor) -> Tensor:
        """``Ṁ(q, q̇)``: ``(B, 2, 2)``."""
        d = -self.h_c * torch.sin(q[:, 1]) * qd[:, 1]
        z = torch.zeros_like(d)
        return torch.stack([torch.stack([2 * d, d], 1), torch.stack([d, z], 1)], 1)

    def coriolis_matrix(self, q: Tensor, qd: Tensor) -> Tensor:
        """``C(q, q̇)`` with ``Ṁ − 2C`` skew-symmetric: ``(B, 2, 2)``."""
        hs = self.h_c * torch.sin(q[:, 1])
        z = torch.zeros_like(hs)
        return torch.stack([torch.stack([-hs * qd[:, 1], -hs * (qd[:, 0] + qd[:, 1])], 1),
                            torch.stack([hs * qd[:, 0], z], 1)], 1)

    def coriolis(self, q: Tensor, qd: Tensor) -> Tensor:
        """``C(q, q̇) q̇ = h sin q2 [−(2 q̇1 q̇2 + q̇2²), q̇1²]``: ``(B, 2)``."""
        hs = self.h_c * torch.sin(q[:, 1])
        return torch.stack([-hs * (2 * qd[:, 0] * qd[:, 1] + qd[:, 1] ** 2), hs * qd[:, 0] ** 2], 1)

    def gravity(self, q: Tensor) -> Tensor:
        """``G(q)``: ``(B, 2)``."""
        c12 = torch.cos(q[:, 0] + q[:, 1])
        g1 = (self.m1 + self.m2) * self.g * self.l1 * torch.cos(q[:, 0]) + self.m2 * self.g * self.l2 * c12
        return torch.stack([g1, self.m2 * self.g * self.l2 * c12], 1)

    def inverse_dynamics(self, q: Tensor, qd: Tensor, qdd: Tensor) -> Tensor:
        """``U = M(q) q̈ + C(q, q̇) q̇ + G(q)``: ``(B, 2)``."""
        return torch.einsum("bij,bj->bi", self.mass_matrix(q), qdd) + self.coriolis(q, qd) + self.gravity(q)

    @staticmethod
    def _inv2(M: Tensor) -> Tensor:
        a, b, c, d = M[:, 0, 0], M[:, 0, 1], M[:, 1, 0], M[:, 1, 1]
        det = a * d - b * c
        return torch.stack([torch.stack([d, -b], 1), torch.stack([-c, a], 1)], 1) / det.reshape(-1, 1, 1)

    # ------------------------------------------------------------------ normal form
    def io_model(self, x):
        q, qd = self.split(x)
        Minv = self._inv2(self.mass_matrix(q))
        A = -torch.einsum("bij,bj->bi", Minv, self.coriolis(q, qd) + self.gravity(q))
        return A, Minv

    def ideal_control(self, x, nu):
        q, qd = self.split(x)
        return self.inverse_dynamics(q, qd, nu)

    def b_d(self, x):
        """``(1 + √2) h_max |q̇2| ≥ ‖Ṁ‖₂ = ‖d/dt B⁻¹‖₂``: ``(B,)``."""
        return (1.0 + math.sqrt(2.0)) * self.h_max * x[:, 3].abs()

    def f(self, t, x, u):
        # closed form of q̈ = M⁻¹(U − C q̇ − G) (2 × 2 inverse written out: fewer small tensor ops per stage)
        q1, qd1, q2, qd2 = x.unbind(1)
        c2, s2 = torch.cos(q2), torch.sin(q2)
        a = self.m2 * self.l2 ** 2
        m11 = (self.m1 + self.m2) * self.l1 ** 2 + a + 2 * self.h_c * c2
        m12 = a + self.h_c * c2
        hs = self.h_c * s2
        c12 = torch.cos(q1 + q2)
        g2 = self.m2 * self.g * self.l2 * c12
        g1 = (self.m1 + self.m2) * self.g * self.l1 * torch.cos(q1) + g2
        r1 = u[:, 0] + hs * (2 * qd1 * qd2 + qd2 * qd2) - g1
        r2 = u[:, 1] - hs * qd1 * qd1 - g2
        det = m11 * a - m12 * m12
        qdd1 = (a * r1 - m12 * r2) / det
        qdd2 = (m11 * r2 - m12 * r1) / det
        return torch.stack([qd1, qdd1, qd2, qdd2], 1)

    def energy(self, x: Tensor) -> Tensor:
        """Kinetic plus potential energy (J): ``(B,)`` (potential zero at the shoulder height)."""
        q, qd = self.split(x)
        K = 0.5 * torch.einsum("bi,bij,bj->b", qd, self.mass_matrix(q), qd)
        P = ((self.m1 + self.m2) * self.g * self.l1 * torch.sin(q[:, 0])
             + self.m2 * self.g * self.l2 * torch.sin(q[:, 0] + q[:, 1]))
        return K + P
