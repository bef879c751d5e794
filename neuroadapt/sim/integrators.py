"""Fixed-step explicit integrators on flat state tensors.

The loop packs every continuous state of every block into one ``(B, N)`` tensor and
advances it with one of these rules, so the combination costs a handful of tensor
operations whatever the number of blocks.  ``f(t, y)`` returns ``(dy, aux)``; the
``aux`` of the first stage (the signals at the start of the step) is returned to the
caller for recording, metrics and the exact updates.
"""
from __future__ import annotations

from typing import Any, Callable, Tuple

import torch

Tensor = torch.Tensor
Deriv = Callable[[Tensor, Tensor], Tuple[Tensor, Any]]

METHODS = ("rk4", "euler", "heun")


def euler_step(f: Deriv, t: Tensor, y: Tensor, dt: float):
    """Forward Euler, ``y + dt f(t, y)``; first order."""
    k1, aux = f(t, y)
    return y + dt * k1, aux


def heun_step(f: Deriv, t: Tensor, y: Tensor, dt: float):
    """Heun's method (explicit trapezoid); second order."""
    k1, aux = f(t, y)
    k2, _ = f(t + dt, y + dt * k1)
    return y + (0.5 * dt) * (k1 + k2), aux


def rk4_step(f: Deriv, t: Tensor, y: Tensor, dt: float):
    """Classical fourth-order Runge–Kutta; local error O(dt^5), global O(dt^4)."""
    h2 = 0.5 * dt
    k1, aux = f(t, y)
    k2, _ = f(t + h2, y + h2 * k1)
    k3, _ = f(t + h2, y + h2 * k2)
    k4, _ = f(t + dt, y + dt * k3)
    return y + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4), aux


STEPPERS = {"rk4": rk4_step, "euler": euler_step, "heun": heun_step}


def odeint_fixed(func: Callable[[Tensor, Tensor], Tensor], y0: Tensor, t0: float, dt: float, n_steps: int,
                 method: str = "rk4") -> Tensor:
    """Integrate ``dy/dt = func(t, y)`` for ``n_steps`` fixed steps; returns ``(n_steps + 1, *y0.shape)``.

    A small functional entry point (used by tests and by users who only need an ODE solver).
    """
    if method not in STEPPERS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    step = STEPPERS[method]
    f = lambda t, y: (func(t, y), None)  # noqa: E731
    out = [y0]
    y = y0
    t = torch.as_tensor(t0, dtype=y0.dtype)
    for k in range(n_steps):
        y, _ = step(f, t0 + k * dt + 0 * t, y, dt)
        out.append(y)
    return torch.stack(out)
