"""Backstepping ARC/DRC/AC (Yao & Tomizuka 1997), estimate maps and semi-strict-feedback plants.

Every test checks a property that breaks if the code is wrong: the torch.func partials
against the sheet's hand-derived n = 2 formulas and finite differences, the n = 3
recursion against the Lyapunov identity (exact, forward-mode derivative along the closed
loop) and against an independent sympy implementation of the Krstić–Kanellakopoulos–
Kokotović tuning-function law, the projection's set, smoothness and derivative bound.
"""
import math

import numpy as np
import pytest
import sympy as sp
import torch
from torch.func import grad, jvp

from neuroadapt.controllers.backstepping import (KAPPA, BacksteppingARC, DerivativeReference, SineWithDerivatives,
                                                 backstepping_ac, backstepping_drc, lyapunov_bound)
from neuroadapt.errors import BuildError, ConfigError
from neuroadapt.estimators import IdentityMap, SmoothBoxProjection
from neuroadapt.plants.strict_feedback import SemiStrictFeedbackPlant
from neuroadapt.registry import lookup
from neuroadapt.sim import ClosedLoop
from papers_repro.yao1997.blocks import YaoTomizukaExample

torch.set_default_dtype(torch.float64)

K, EPS, W, GAMMA, BETA = [5.0, 5.0], [0.5, 1.0], [1.0, 0.5], [5e5, 1.5e5], [80.0, 1600.0]
TH_MIN, TH_MAX, EPS_TH = np.array([-3.0, -4.0]), np.array([0.0, 0.0]), np.array([1.0, 1.0])


def example(modes, d=0.0, x0=(0.0, 0.0), **kw):
    plant = YaoTomizukaExample(d1=d, d2=d, x0=x0)
    proj = SmoothBoxProjection(plant.THETA_MIN, plant.THETA_MAX, 1.0)
    args = dict(k=K, eps=EPS, w=W, Gamma=GAMMA, projection=proj, beta=BETA, mode=modes)
    args.update(kw)
    ctrl = BacksteppingARC(**args)
    ref = SineWithDerivatives(0.1, 0.5 * math.pi, order=2)
    return ClosedLoop(plant, ctrl, reference=ref), plant, ctrl, ref


def random_points(B, seed, theta_scale=2.0):
    g = torch.Generator().manual_seed(seed)
    x = 0.3 * torch.randn(B, 2, generator=g)
    th = theta_scale * torch.randn(B, 2, generator=g) - 1.0  # inside and outside the box
    Xd = 0.2 * torch.randn(B, 3, generator=g)
    t = torch.tensor(0.37 + 0.1 * seed)
    return x, th, Xd, t


# ---------------------------------------------------------------- the sheet's hand-derived n = 2 law
def pi43(v):
    """Eq. (43), independent closed form: projected value and derivative."""
    v = np.asarray(v, dtype=float)
    up = TH_MAX + EPS_TH * (1 - np.exp(-(v - TH_MAX) / EPS_TH))
    dn = TH_MIN - EPS_TH * (1 - np.exp((v - TH_MIN) / EPS_TH))
    val = np.where(v > TH_MAX, up, np.where(v < TH_MIN, dn, v))
    der = np.where(v > TH_MAX, np.exp(-(v - TH_MAX) / EPS_TH), np.where(v < TH_MIN, np.exp((v - TH_MIN) / EPS_TH), 1.0))
    return val, der


def hand_n2(x, th, Xd, t, mode):
    """yao_tomizuka_arc.md §5.3–5.4 (ARC, DRC) and the AC bullet list, written out by hand."""
    x1, x2 = x[:, 0], x[:, 1]
    k1, k2 = K
    e1, e2 = EPS
    w1, w2 = W
    G = np.diag(GAMMA) * (0.0 if mode == "DRC" else 1.0)
    if mode == "AC":
        thp, dpi = th, np.ones_like(th)
        thM, d1, d2 = np.zeros(2), 0.0, 0.0
    else:
        thp, dpi = pi43(th)
        thM, d1, d2 = TH_MAX - TH_MIN + EPS_TH, 2.0, 2.0
    x1d, dx1d, ddx1d = Xd[:, 0], Xd[:, 1], Xd[:, 2]
    z1 = x1 - x1d
    h1 = thM[0] * x1 ** 2 + d1
    T1 = np.tanh(h1 * z1 / e1)
    S1 = 1 - T1 ** 2
    a1 = dx1d - thp[:, 0] * x1 ** 2 - k1 * z1 - h1 * T1
    dh1 = 2 * thM[0] * x1
    da_dx1 = -2 * thp[:, 0] * x1 - k1 - dh1 * T1 - h1 * S1 / e1 * (dh1 * z1 + h1)
    da_dth = np.stack([-x1 ** 2 * dpi[:, 0], np.zeros_like(x1)], 1)
    da_dxd = k1 + h1 ** 2 * S1 / e1
    da_dt = da_dxd * dx1d + ddx1d
    z2 = x2 - a1
    phi1 = np.stack([x1 ** 2, np.zeros_like(x1)], 1)
    phi2 = np.stack([np.zeros_like(x1), (x1 ** 2 + x2 ** 2) * np.sin(t) ** 2], 1)
    om2 = phi2 - da_dx1[:, None] * phi1
    tau = w1 * z1[:, None] * phi1 + w2 * z2[:, None] * om2
    h2 = thM @ np.abs(om2).T + d2 + d1 * np.abs(da_dx1)
    u = (-(thp * om2).sum(1) + da_dx1 * x2 + (da_dth * (tau @ G)).sum(1) + da_dt - (w1 / w2) * z1 - k2 * z2
         - h2 * np.tanh(h2 * z2 / e2))
    return dict(a1=a1, da_dx1=da_dx1, da_dth=da_dth, da_dxd=da_dxd, z=np.stack([z1, z2], 1), tau=tau, u=u,
                h=np.stack([h1, h2], 1), thdot=tau @ G)


@pytest.mark.parametrize("mode", ["ARC", "DRC", "AC"])
def test_torch_func_partials_match_hand_derived_n2_formulas(mode):
    loop, plant, ctrl, ref = example(mode)
    x, th, Xd, t = random_points(64, 1)
    with torch.no_grad():
        u, aux = ctrl.evaluate(t, x, th, Xd)
        thdot = ctrl.theta_rate(th, aux["tau"])
    ref_ = hand_n2(x.numpy(), th.numpy(), Xd.numpy(), float(t), mode)
    np.testing.assert_allclose(aux["dalpha_dx"][:, 0].numpy(), ref_["da_dx1"], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(aux["dalpha_dx"][:, 1].numpy(), 0.0)  # α_1 does not depend on x_2
    np.testing.assert_allclose(aux["dalpha_dtheta"].numpy(), ref_["da_dth"], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(aux["dalpha_dxd"][:, 0].numpy(), ref_["da_dxd"], rtol=1e-12)
    np.testing.assert_allclose(aux["dalpha_dxd"][:, 1].numpy(), 1.0, rtol=1e-14)
    np.testing.assert_array_equal(aux["dalpha_dxd"][:, 2].numpy(), 0.0)
    np.testing.assert_array_equal(aux["dalpha_dt_explicit"].numpy(), 0.0)  # φ_1 has no explicit t
    np.testing.assert_allclose(aux["z"].numpy(), ref_["z"], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(aux["h"].numpy(), ref_["h"], rtol=1e-12)
    np.testing.assert_allclose(aux["tau"].numpy(), ref_["tau"], rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(u.numpy(), ref_["u"], rtol=1e-10)
    np.testing.assert_allclose(thdot.numpy(), ref_["thdot"], rtol=1e-11, atol=1e-9)


@pytest.mark.parametrize("mode", ["ARC", "AC"])
def test_torch_func_partials_match_central_finite_differences(mode):
    loop, plant, ctrl, ref = example(mode)
    x, th, Xd, t = random_points(16, 2)
    tb = t.expand(16).clone()
    with torch.no_grad():
        _, aux = ctrl._alpha(2, x, th, Xd, tb)

        def a1(xx, tt, XX, tb_):
            return ctrl._alpha(1, xx, tt, XX, tb_)[0]

        h = 1e-6
        args = [x, th, Xd, tb]
        names = ["dalpha_dx", "dalpha_dtheta", "dalpha_dxd", "dalpha_dt_explicit"]
        for i, name in enumerate(names):
            A = args[i]
            cols = A.shape[1] if A.ndim == 2 else 1
            for c in range(cols):
                E = torch.zeros_like(A)
                if A.ndim == 2:
                    E[:, c] = h
                else:
                    E[:] = h
                p = list(args)
                m = list(args)
                p[i] = A + E
                m[i] = A - E
                fd = (a1(*p) - a1(*m)) / (2 * h)
                got = aux[name][:, c] if A.ndim == 2 else aux[name]
                np.testing.assert_allclose(got.numpy(), fd.numpy(), rtol=1e-6, atol=1e-6, err_msg=f"{name}[{c}]")


# ---------------------------------------------------------------- general n: a third-order plant
THETA3 = torch.tensor([0.5, -1.0, 0.3])


def _phi3(t, x):
    x1, x2, x3 = x[:, 0], x[:, 1], x[:, 2]
    z = torch.zeros_like(x1)
    r1 = torch.stack([x1, z, torch.sin(x1)], -1)
    r2 = torch.stack([x1 * x2, x2 * x2 * torch.cos(t), z], -1)
    r3 = torch.stack([z, x3 * torch.cos(t), x1 * x1 + x2 + x3], -1)
    return torch.stack([r1, r2, r3], 1)


def _phi0_3(t, x):
    return torch.stack([torch.zeros_like(x[:, 0]), 0.3 * x[:, 0], -x[:, 1] * torch.cos(x[:, 0])], 1)


def _sigma3(t, x):
    return 1 + 0.5 * torch.cos(x[:, 0])


def _delta3(t, x):
    one = torch.ones_like(x[:, 0])
    return 0.1 * torch.stack([torch.sin(3 * x[:, 2]), torch.cos(x[:, 0] * x[:, 1]), torch.sin(t) * one], 1)


def third_order(mode, modification=None, beta=(6.0, 12.0, 8.0), x0=(0.2, -0.1, 0.3), theta0=None):
    plant = SemiStrictFeedbackPlant(3, 3, THETA3, _phi3, Delta=_delta3, sigma=_sigma3, phi0=_phi0_3, x0=x0,
                                    delta_bound=[0.1, 0.1, 0.1])
    proj = SmoothBoxProjection([-1.0, -2.0, -1.0], [1.0, 0.0, 1.0], 0.5, order=2)
    G = torch.tensor([[2.0, 0.3, 0.0], [0.3, 1.0, 0.0], [0.0, 0.0, 1.5]])
    ctrl = BacksteppingARC(k=[2.0, 3.0, 4.0], eps=[0.5, 0.4, 0.3], w=[1.0, 0.7, 1.3], Gamma=G, projection=proj,
                           beta=beta, mode=mode, rho=0.01, modification=modification, theta0=theta0)
    ref = SineWithDerivatives(0.5, 1.3, order=3)
    return ClosedLoop(plant, ctrl, reference=ref), plant, ctrl, ref


def z_along_flow(ctrl, plant, ref, x, th, Xl, t):
    """z, its exact time derivative along the closed loop (forward mode through the nested grads), aux."""
    B = x.shape[0]
    sig = {"t": t, "r": ref(t), "x": x}
    Xd = ctrl.desired(t, {"theta_hat": th, "x_d": Xl}, sig)
    u, aux = ctrl.evaluate(t, x, th, Xd)
    thdot = ctrl.theta_rate(th, aux["tau"])
    dx = plant.f(t, x, u.unsqueeze(1))

    def zfun(xx, tth, XX, tt):
        sg = {"t": tt, "r": ref(tt.unsqueeze(1)), "x": xx}
        Xd_ = ctrl.desired(tt, {"x_d": XX}, sg)
        z = [xx[:, 0] - Xd_[:, 0]]
        for j in range(1, ctrl.n):
            a, _ = ctrl._alpha(j, xx, tth, Xd_, tt)
            z.append(xx[:, j] - a)
        return torch.stack(z, 1)

    tb = t.expand(B).clone()
    z, zdot = jvp(zfun, (x, th, Xl, tb), (dx, thdot, Xd[:, 1:], torch.ones(B)))
    return z, zdot, aux, thdot, Xd


def omega_and_dbar(ctrl, plant, x, th, Xd, t):
    """ω_j and Δ̄_j (eq. 18) from the partials of every α_{j−1}."""
    B, n = x.shape
    tb = t.expand(B).clone()
    Ph, Dl = plant.phi(t, x), plant.Delta(t, x)
    gxs = [torch.zeros(B, n)]
    for j in range(2, n + 1):
        gxs.append(ctrl._alpha(j, x, th, Xd, tb)[1]["dalpha_dx"])
    om = torch.stack([Ph[:, j] - (gxs[j][:, :j, None] * Ph[:, :j]).sum(1) for j in range(n)], 1)
    Dbar = torch.stack([Dl[:, j] - (gxs[j][:, :j] * Dl[:, :j]).sum(1) for j in range(n)], 1)
    return om, Dbar


def third_order_points(B=6, seed=0, scale=1.0):
    g = torch.Generator().manual_seed(seed)
    return (0.5 * torch.randn(B, 3, generator=g), scale * torch.randn(B, 3, generator=g),
            0.3 * torch.randn(B, 3, generator=g), torch.tensor(0.7))


@pytest.mark.parametrize("mode", ["ARC", "DRC", "AC"])
def test_n3_lyapunov_identity_of_eqs_21_to_32_holds_exactly(mode):
    """dV_s/dt = −Σ w_j z_j [k_j z_j + h_j tanh(h_j z_j/ε_j) − Δ̄_j + θ̃_πᵀω_j] (eqs. 22, 30), n = 3.

    This exercises every term of the recursion (18)–(20) — the cross term p_{j−1}Γω_j, the chain
    rule through a C² projection, φ0, σ(x), a non-diagonal Γ, weights — since any error leaves
    a residual in the identity."""
    loop, plant, ctrl, ref = third_order(mode)
    x, th, Xl, t = third_order_points()
    with torch.no_grad():
        z, zdot, aux, thdot, Xd = z_along_flow(ctrl, plant, ref, x, th, Xl, t)
        om, Dbar = omega_and_dbar(ctrl, plant, x, th, Xd, t)
    w, k, eps, h = ctrl.w, ctrl.k, ctrl.eps, aux["h"]
    th_t = aux["theta_pi"] - THETA3
    lhs = (w * z * zdot).sum(1)
    rhs = -(w * z * (k * z + h * torch.tanh(h * z / eps) - Dbar + (th_t[:, None, :] * om).sum(-1))).sum(1)
    np.testing.assert_allclose(lhs.numpy(), rhs.numpy(), rtol=1e-10)
    if mode != "AC":  # Theorem 1(a): the pointwise bound behind eq. (32)
        assert bool((lhs <= -(w * k * z * z).sum(1) + KAPPA * (w * eps).sum(1)).all())


def test_ac_with_modification_satisfies_the_tuning_function_identity():
    """AC with dθ̂/dt = Γ(τ − m(θ̂)): V = V_s + ½θ̃ᵀΓ⁻¹θ̃ has
    dV/dt = −Σ w k z² + Σ w z Δ̄ − θ̃ᵀ m(θ̂)
    (the f_s plug-in of Tao 2001, eq. 10.145, for n = 3)."""
    mod = lambda th: 0.7 * th * (th * th).sum(1, keepdim=True)  # noqa: E731
    loop, plant, ctrl, ref = third_order("AC", modification=mod)
    x, th, Xl, t = third_order_points(seed=3)
    with torch.no_grad():
        z, zdot, aux, thdot, Xd = z_along_flow(ctrl, plant, ref, x, th, Xl, t)
        om, Dbar = omega_and_dbar(ctrl, plant, x, th, Xd, t)
    w, k = ctrl.w, ctrl.k
    G = ctrl.Gamma[0]
    Vdot = (w * z * zdot).sum(1) + ((th - THETA3) * torch.linalg.solve(G, thdot.T).T).sum(1)
    rhs = -(w * z * (k * z - Dbar)).sum(1) - ((th - THETA3) * mod(th)).sum(1)
    np.testing.assert_allclose(Vdot.numpy(), rhs.numpy(), rtol=1e-10)


def _kkk_sympy(n_rng_seed=0):
    """Independent tuning-function design of Krstić, Kanellakopoulos & Kokotović (1992; 1995 Table 4.1)
    for ẋ1 = x2 + θᵀφ1(x1), ẋ2 = x3 + θᵀφ2(x1,x2), ẋ3 = u + θᵀφ3(x), by sympy differentiation."""
    x1, x2, x3, a, b = sp.symbols("x1 x2 x3 th1 th2")
    yr = sp.symbols("yr0:4")
    X = [x1, x2, x3]
    th = sp.Matrix([a, b])
    phis = [sp.Matrix([x1 ** 2, sp.sin(x1)]), sp.Matrix([x1 * x2, x2 ** 2]), sp.Matrix([x3 * x1, x1 + x2 * x3])]
    c = [2, 3, 4]
    G = sp.Matrix([[2, sp.Rational(1, 2)], [sp.Rational(1, 2), 1]])
    z, alpha, wv, dth = [], [], [], []
    tau = sp.zeros(2, 1)
    a_prev = sp.Integer(0)
    for i in range(1, 4):
        zi = X[i - 1] - yr[i - 1] - a_prev
        if i == 1:
            wi = phis[0]
        else:
            wi = phis[i - 1] - sum((sp.diff(a_prev, X[k]) * phis[k] for k in range(i - 1)), sp.zeros(2, 1))
        tau = tau + wi * zi
        ai = -c[i - 1] * zi - (wi.T * th)[0]
        if i > 1:
            ai += -z[-1]
            ai += sum(sp.diff(a_prev, X[k]) * X[k + 1] + sp.diff(a_prev, yr[k]) * yr[k + 1] for k in range(i - 1))
            ai += (sp.Matrix([[sp.diff(a_prev, a), sp.diff(a_prev, b)]]) * G * tau)[0]
            for kk in range(2, i):
                ai += (dth[kk - 2] * G * wi)[0] * z[kk - 1]  # ∂α_{k−1}/∂θ̂ Γ w_i z_k
        dth.append(sp.Matrix([[sp.diff(ai, a), sp.diff(ai, b)]]))
        z.append(zi)
        wv.append(wi)
        alpha.append(ai)
        a_prev = ai
    u = alpha[-1] + yr[3]
    thdot = G * tau
    args = (x1, x2, x3, a, b) + yr
    return sp.lambdify(args, u, "numpy"), sp.lambdify(args, list(thdot), "numpy")


def _phi_kkk(t, x):
    x1, x2, x3 = x[:, 0], x[:, 1], x[:, 2]
    return torch.stack([torch.stack([x1 * x1, torch.sin(x1)], -1), torch.stack([x1 * x2, x2 * x2], -1),
                        torch.stack([x3 * x1, x1 + x2 * x3], -1)], 1)


def test_ac_reduces_to_kkk_tuning_function_law_n3():
    """AC with w = 1 and no trajectory filter is the KKK (1992) tuning-function law: u and dθ̂/dt
    agree with an independent sympy implementation of the textbook recursion."""
    u_fn, thdot_fn = _kkk_sympy()
    plant = SemiStrictFeedbackPlant(3, 2, [0.3, -0.4], _phi_kkk)
    G = torch.tensor([[2.0, 0.5], [0.5, 1.0]])
    ctrl = BacksteppingARC.ac(k=[2.0, 3.0, 4.0], eps=[1.0, 1.0, 1.0], Gamma=G)
    ref = SineWithDerivatives(0.4, 1.1, order=3)
    ClosedLoop(plant, ctrl, reference=ref)
    g = torch.Generator().manual_seed(5)
    B = 8
    x = 0.6 * torch.randn(B, 3, generator=g)
    th = torch.randn(B, 2, generator=g)
    t = torch.tensor(0.9)
    Yr = ref(t).expand(B, 4)
    with torch.no_grad():
        u, aux = ctrl.evaluate(t, x, th, Yr)
        thdot = ctrl.theta_rate(th, aux["tau"])
    cols = [x[:, 0], x[:, 1], x[:, 2], th[:, 0], th[:, 1]] + [Yr[:, k] for k in range(4)]
    u_ref = u_fn(*[c.numpy() for c in cols])
    thd_ref = np.stack(thdot_fn(*[c.numpy() for c in cols]), 1)
    np.testing.assert_allclose(u.numpy(), u_ref, rtol=1e-10)
    np.testing.assert_allclose(thdot.numpy(), thd_ref, rtol=1e-10, atol=1e-12)


def test_arc_parametric_only_lyapunov_function_is_nonincreasing():
    """Theorem 1(b), eq. (42): with Δ ≡ 0, V_a = V_s + V_θ (eq. 6) has
    dV_a/dt = −Σ w z [k z + h tanh(h z/ε)] <= −Σ w k z²; uses eq. (7) ∂V_θ/∂θ̂ = θ̃_πᵀΓ⁻¹."""
    loop, plant, ctrl, ref = example("ARC", d=0.0)
    x, th, Xd, t = random_points(32, 4)
    Xl = Xd[:, :2]
    theta = plant.theta[0]
    proj = ctrl.projection
    gdiag = torch.tensor(GAMMA)
    with torch.no_grad():
        z, zdot, aux, thdot, Xd_full = z_along_flow(ctrl, plant, ref, x, th, Xl, t)
        _, Vth_dot = jvp(lambda v: proj.lyapunov(v, theta, gdiag), (th,), (thdot,))
    w, k, eps, h = ctrl.w, ctrl.k, ctrl.eps, aux["h"]
    Va_dot = (w * z * zdot).sum(1) + Vth_dot
    rhs = -(w * z * (k * z + h * torch.tanh(h * z / eps))).sum(1)
    np.testing.assert_allclose(Va_dot.numpy(), rhs.numpy(), rtol=1e-8)
    assert bool((Va_dot <= -(w * k * z * z).sum(1) + 1e-12).all())


@pytest.mark.parametrize("mode", ["ARC", "DRC"])
def test_lyapunov_function_decreases_outside_the_ball_of_theorem_1(mode):
    """dV_s/dt <= −2k_V V_s + κ ε_V, so V_s decreases wherever V_s > κ ε_V /(2 k_V) (= 0.02785 for the
    example), for the worst disturbance d = 2, estimates inside and far outside Ω_θ."""
    loop, plant, ctrl, ref = example(mode, d=2.0)
    g = torch.Generator().manual_seed(7)
    B = 256
    ball = KAPPA * (1.0 * 0.5 + 0.5 * 1.0) / (2 * 5.0)
    # points with V_s = 1.02 × ball: pick z on that ellipse, then x_2 = α_1 + z_2
    ang = 2 * math.pi * torch.rand(B, generator=g)
    r = math.sqrt(2 * 1.02 * ball)
    z1, z2 = r * torch.cos(ang), r * torch.sin(ang) / math.sqrt(W[1])
    Xd = 0.2 * torch.randn(B, 3, generator=g)
    th = 3.0 * torch.randn(B, 2, generator=g)
    x1 = Xd[:, 0] + z1
    t = torch.tensor(1.3)
    with torch.no_grad():
        a1 = ctrl._alpha(1, torch.stack([x1, torch.zeros(B)], 1), th, Xd, t.expand(B))[0]
        x = torch.stack([x1, a1 + z2], 1)
        z, zdot, aux, _, _ = z_along_flow(ctrl, plant, ref, x, th, Xd[:, :2], t)
    Vs = 0.5 * (ctrl.w * z * z).sum(1)
    Vs_dot = (ctrl.w * z * zdot).sum(1)
    np.testing.assert_allclose(Vs.numpy(), 1.02 * ball, rtol=1e-9)
    assert bool((Vs_dot <= -2 * 5.0 * Vs + KAPPA * 1.0 + 1e-12).all())
    assert bool((Vs_dot < 0).all())


# ---------------------------------------------------------------- configurations
def test_drc_has_zero_adaptation_and_keeps_its_initial_estimate():
    loop, plant, ctrl, ref = example("DRC", d=0.02, theta0=[-1.0, -2.0])
    x, th, Xd, t = random_points(8, 5)
    with torch.no_grad():
        u, aux = ctrl.evaluate(t, x, th, Xd)
        assert bool((ctrl.theta_rate(th, aux["tau"]) == 0).all())
        assert bool((aux["tau"].abs() > 0).any())  # τ itself is not zero: Γ = 0 is what stops adaptation
    res = loop.simulate(0.1, 2e-3)
    th_rec = res.trajectory["ctrl.theta_hat"]
    assert np.all(th_rec == np.array([-1.0, -2.0]))


def test_drc_and_ac_factories_and_registry_build_the_same_controller():
    assert lookup("controller", "backstepping_arc") is BacksteppingARC
    c1 = backstepping_drc(k=K, eps=EPS, Gamma=GAMMA)
    c2 = backstepping_ac(k=K, eps=EPS, Gamma=GAMMA)
    assert c1.modes == ["DRC"] and c2.modes == ["AC"]
    assert BacksteppingARC.drc(k=K, eps=EPS, Gamma=GAMMA).modes == ["DRC"]
    assert lookup("plant", "yao_tomizuka_example") is YaoTomizukaExample
    assert lookup("reference", "sine_with_derivatives") is SineWithDerivatives


def test_ac_reads_the_raw_estimate_and_has_no_robust_term():
    loop, plant, ctrl, ref = example(["ARC", "AC"])
    x, th, Xd, t = random_points(2, 6, theta_scale=5.0)
    th = torch.tensor([[3.0, -7.0], [3.0, -7.0]])  # outside the box
    with torch.no_grad():
        _, aux = ctrl.evaluate(t, x, th, Xd)
    assert torch.equal(aux["theta_pi"][1], th[1])
    assert bool(proj_in_set(ctrl.projection, aux["theta_pi"][:1]))
    assert bool((aux["h"][1] == 0).all()) and bool((aux["h"][0] > 0).all())


def proj_in_set(proj, v):
    return proj.contains(v).all()


@pytest.mark.slow  # over 10 s
def test_batched_modes_equal_single_runs():
    loop, *_ = example(["ARC", "DRC", "AC"], d=torch.tensor([0.02, 0.02, 0.02]))
    res = loop.simulate(0.2, 2e-3, batch=3)
    for i, m in enumerate(["ARC", "DRC", "AC"]):
        loop1, *_ = example(m, d=0.02)
        r1 = loop1.simulate(0.2, 2e-3)
        np.testing.assert_allclose(res.trajectory["e"][:, i], r1.trajectory["e"][:, 0], rtol=1e-12, atol=1e-16)
        np.testing.assert_allclose(res.trajectory["ctrl.theta_hat"][:, i], r1.trajectory["ctrl.theta_hat"][:, 0],
                                   rtol=1e-12, atol=1e-14)


# ---------------------------------------------------------------- trajectory initialisation
@pytest.mark.parametrize("mode", ["ARC", "DRC", "AC"])
def test_trajectory_initialisation_gives_z_zero_and_the_footnote_input(mode):
    """Lemma 5 (eq. 38) for the example: z(0) = 0 and u(0) = β_1 ẏ_d(0) = 4π with x(0) = 0."""
    loop, plant, ctrl, ref = example(mode, d=0.02)
    res = loop.simulate(0.004, 2e-3)
    assert np.abs(res.trajectory["z"][0]).max() == 0.0
    np.testing.assert_allclose(res.trajectory["u"][0, 0, 0], 4 * math.pi, rtol=1e-14)


@pytest.mark.parametrize("mode", ["ARC", "AC"])
def test_trajectory_initialisation_gives_z_zero_for_n3_from_any_state(mode):
    """Lemma 5 for n = 3 with φ0, σ(x), time-varying φ and θ̂(0) outside Ω_θ."""
    B = 4
    g = torch.Generator().manual_seed(11)
    x0 = 0.5 * torch.randn(B, 3, generator=g)
    th0 = 1.5 * torch.randn(B, 3, generator=g)
    loop, plant, ctrl, ref = third_order(mode, x0=x0, theta0=th0)
    S0 = loop.initial_state(B)
    t0 = torch.zeros(())
    with torch.no_grad():
        sig = loop.outputs(t0, loop.unpack(loop.pack(S0, B)), None)
    assert sig["z"].abs().max().item() < 1e-12
    assert sig["e_y"].abs().min().item() > 1e-3  # the planning error x_1d(0) − y_d(0) is not zero


def test_without_filter_the_controller_tracks_y_d_directly():
    plant = YaoTomizukaExample(x0=(0.05, 0.0))
    ctrl = BacksteppingARC.ac(k=K, eps=EPS, Gamma=GAMMA, w=W)
    ref = SineWithDerivatives(0.1, 0.5 * math.pi, order=2)
    loop = ClosedLoop(plant, ctrl, reference=ref)
    assert "x_d" not in ctrl.state_decl() and not ctrl.trajectory_init
    res = loop.simulate(0.01, 2e-3)
    np.testing.assert_allclose(res.trajectory["e"][0, 0, 0], 0.05)  # z_1(0) = x_1(0) − y_d(0)
    np.testing.assert_allclose(res.trajectory["e"], res.trajectory["e_y"])


# ---------------------------------------------------------------- estimate maps
@pytest.mark.parametrize("order", [1, 2, 3])
def test_smooth_projection_is_identity_on_the_box_and_maps_into_the_widened_box(order):
    P = SmoothBoxProjection([-3.0, -4.0], [0.0, 0.0], [1.0, 0.5], order=order)
    inside = torch.stack([torch.linspace(-3, 0, 101), torch.linspace(-4, 0, 101)], 1)
    assert torch.equal(P(inside), inside)
    wild = torch.stack([torch.linspace(-1e3, 1e3, 20001), torch.linspace(1e3, -1e3, 20001)], 1)
    out = P(wild)
    assert bool(P.contains(out).all())
    assert bool((out[:, 0] >= -4.0).all() and (out[:, 0] <= 1.0).all() and (out[:, 1] >= -4.5).all())
    mid = P(wild[9970:10031])  # |θ̂| <= 3: strictly inside the widened box
    assert bool((mid[:, 0] > -4.0).all() and (mid[:, 0] < 1.0).all() and (mid[:, 1] > -4.5).all())
    # monotone nondecreasing component-wise
    assert bool((torch.diff(out[:, 0]) >= 0).all()) and bool((torch.diff(out[:, 1]) <= 0).all())


@pytest.mark.parametrize("order", [1, 2, 3])
def test_projection_derivative_is_bounded_by_one_and_matches_autograd_and_fd(order):
    P = SmoothBoxProjection([-3.0, -4.0], [0.0, 0.0], 1.0, order=order)
    v = torch.stack([torch.linspace(-9, 6, 3001), torch.linspace(-10, 5, 3001)], 1)
    d = P.derivative(v)
    assert bool((d > 0).all()) and bool((d <= 1).all())
    with torch.no_grad():
        ga = grad(lambda q: P(q).sum())(v)
    np.testing.assert_allclose(ga.numpy(), d.numpy(), rtol=1e-12, atol=1e-15)
    h = 1e-6
    fd = (P(v + h) - P(v - h)) / (2 * h)
    np.testing.assert_allclose(fd.numpy(), d.numpy(), atol=2e-7)
    if order == 1:  # eq. (43), the sheet's closed form
        val, der = pi43(v.numpy())
        np.testing.assert_allclose(P(v).numpy(), val, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(d.numpy(), der, rtol=1e-14)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_projection_is_C_order_across_the_faces(order):
    """Derivatives 1..m are continuous at the faces (π^{(k)} = 0 on the box for 2 <= k <= m); the
    (m+1)-th jumps (so eq. 43 is C¹ and nothing more)."""
    P = SmoothBoxProjection([-3.0], [0.0], 1.0, order=order)

    def nth(f, k):
        for _ in range(k):
            f = (lambda g: (lambda q: grad(lambda r: g(r).sum())(q)))(f)
        return f

    base = lambda q: P(q)  # noqa: E731
    for face in (0.0, -3.0):
        left = torch.tensor([[face - 1e-9]])
        right = torch.tensor([[face + 1e-9]])
        with torch.no_grad():
            for kk in range(1, order + 1):
                dl, dr = nth(base, kk)(left).item(), nth(base, kk)(right).item()
                assert abs(dl - dr) < 1e-6, (face, kk, dl, dr)
            dl, dr = nth(base, order + 1)(left).item(), nth(base, order + 1)(right).item()
            assert abs(dl - dr) > 0.1, (face, order + 1, dl, dr)


@pytest.mark.parametrize("order", [1, 2])
def test_projection_lyapunov_term_has_gradient_of_eq_7_and_is_positive_definite(order):
    P = SmoothBoxProjection([-3.0, -4.0], [0.0, 0.0], 1.0, order=order)
    theta = torch.tensor([-2.0, -3.0])
    gam = torch.tensor([5.0, 2.0])
    v = torch.stack([torch.linspace(-8, 5, 401), torch.linspace(6, -9, 401)], 1)
    with torch.no_grad():
        g = grad(lambda q: P.lyapunov(q, theta, gam).sum())(v)
        V = P.lyapunov(v, theta, gam)
    np.testing.assert_allclose(g.numpy(), ((P(v) - theta) / gam).numpy(), rtol=1e-9, atol=1e-12)
    assert bool((V > 0).all())
    assert P.lyapunov(theta.unsqueeze(0), theta, gam).item() == 0.0


def test_identity_map_and_bad_projection_input():
    I = IdentityMap()
    v = torch.randn(3, 2)
    assert torch.equal(I(v), v) and torch.equal(I.derivative(v), torch.ones_like(v))
    with pytest.raises(ConfigError, match="theta_max"):
        SmoothBoxProjection([0.0, 1.0], [0.0, 0.0], 1.0)
    with pytest.raises(ConfigError, match="eps"):
        SmoothBoxProjection([0.0], [1.0], -1.0)
    with pytest.raises(ConfigError, match="order"):
        SmoothBoxProjection([0.0], [1.0], 1.0, order=0)


# ---------------------------------------------------------------- plants, references, build errors
def test_yao_example_plant_matches_its_equations_and_is_semi_strict():
    plant = YaoTomizukaExample(d1=0.3, d2=0.7)
    g = torch.Generator().manual_seed(3)
    x = torch.randn(5, 2, generator=g)
    u = torch.randn(5, 1, generator=g)
    t = torch.tensor(0.8)
    f = plant.f(t, x, u)
    x1, x2 = x[:, 0], x[:, 1]
    f1 = x2 - 2 * x1 ** 2 + 0.3 * torch.sin(2 * x2)
    f2 = u[:, 0] - 3 * (x1 ** 2 + x2 ** 2) * torch.sin(t) ** 2 + 0.7 * torch.cos(3 * x1 * x2)
    np.testing.assert_allclose(f.numpy(), torch.stack([f1, f2], 1).numpy(), rtol=1e-14)
    plant.check_triangular()  # φ is triangular even though Δ_1 depends on x_2
    assert torch.equal(plant.h(t, x), x[:, :1])


def test_non_triangular_phi_is_a_build_error():
    def bad(t, x):
        z = torch.zeros_like(x[:, 0])
        return torch.stack([torch.stack([x[:, 1], z], -1), torch.stack([z, x[:, 0]], -1)], 1)

    plant = SemiStrictFeedbackPlant(2, 2, [1.0, 1.0], bad)
    ctrl = BacksteppingARC.ac(k=K, eps=EPS, Gamma=1.0)
    with pytest.raises(BuildError, match="strict-feedback"):
        ClosedLoop(plant, ctrl, reference=SineWithDerivatives(order=2))


def test_reference_without_enough_derivatives_is_a_build_error():
    plant = YaoTomizukaExample()
    ctrl = BacksteppingARC.ac(k=K, eps=EPS, Gamma=1.0)
    with pytest.raises(BuildError, match="derivatives"):
        ClosedLoop(plant, ctrl, reference=SineWithDerivatives(order=1))
    with pytest.raises(BuildError, match="reference"):
        ClosedLoop(plant, BacksteppingARC.ac(k=K, eps=EPS, Gamma=1.0))


def test_bad_controller_configuration_names_the_field():
    plant = YaoTomizukaExample()
    ref = SineWithDerivatives(order=2)
    with pytest.raises(ConfigError, match="controller.mode"):
        BacksteppingARC(k=K, eps=EPS, Gamma=1.0, mode="MRAC")
    with pytest.raises(ConfigError, match="controller.k"):
        ClosedLoop(plant, BacksteppingARC(k=[5.0, -1.0], eps=EPS, Gamma=1.0, mode="AC"), reference=ref)
    with pytest.raises(ConfigError, match="controller.Gamma"):
        ClosedLoop(plant, BacksteppingARC(k=K, eps=EPS, Gamma=[-1.0, 1.0], mode="AC"), reference=ref)
    with pytest.raises(ConfigError, match="controller.beta"):
        ClosedLoop(plant, BacksteppingARC(k=K, eps=EPS, Gamma=1.0, mode="AC", beta=[-1.0, 2.0]), reference=ref)
    with pytest.raises(ConfigError, match="theta_M"):
        ClosedLoop(plant, BacksteppingARC(k=K, eps=EPS, Gamma=1.0, mode="ARC"), reference=ref)
    with pytest.raises(ConfigError, match="trajectory_init"):
        BacksteppingARC(k=K, eps=EPS, Gamma=1.0, trajectory_init=True)
    # relative degree 3 needs a C² projection
    plant3 = SemiStrictFeedbackPlant(3, 3, THETA3, _phi3)
    ctrl3 = BacksteppingARC(k=[1.0] * 3, eps=[1.0] * 3, Gamma=1.0, projection=SmoothBoxProjection([-1] * 3, [1] * 3))
    with pytest.raises(ConfigError, match="C\\^2"):
        ClosedLoop(plant3, ctrl3, reference=SineWithDerivatives(order=3))


def test_per_member_parameters_must_match_the_batch():
    loop, plant, ctrl, ref = example(["ARC", "DRC", "AC"])
    with pytest.raises(BuildError, match="mode"):
        loop.simulate(0.01, 2e-3, batch=2)


def test_reference_derivatives_are_consistent():
    s = SineWithDerivatives(0.3, 1.7, phase=0.2, order=4)
    a = DerivativeReference(lambda t: 0.3 * torch.sin(1.7 * t + 0.2), order=4)
    for tv in (0.0, 0.4, 2.5):
        t = torch.tensor(tv)
        np.testing.assert_allclose(s(t).numpy(), a(t).numpy(), rtol=1e-12, atol=1e-14)
    h = 1e-5
    t = torch.tensor(1.1)
    fd = (s(t + h) - s(t - h)) / (2 * h)
    np.testing.assert_allclose(fd[0, :-1].numpy(), s(t)[0, 1:].numpy(), rtol=1e-8)


def test_lyapunov_bound_of_theorem_1a_for_the_example():
    b = lyapunov_bound(K, W, EPS, [0.0, 1e9])
    np.testing.assert_allclose(b.numpy(), [0.0, 0.02785], rtol=1e-12)
