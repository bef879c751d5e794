"""Adaptive laws: each term against an independent formula, Γ forms, projection, dead zone, exact update,
and the Lyapunov property of MRAC with an exact regressor."""
import numpy as np
import pytest
import torch

import neuroadapt as na
from neuroadapt.controllers import lyapunov_P

torch.manual_seed(0)
B, n, m, p = 4, 3, 5, 2


def _context():
    g = torch.Generator().manual_seed(1)
    A_c = torch.tensor([[-1.0, 0.3, 0.0], [0.0, -2.0, 0.5], [0.2, 0.0, -1.5]], dtype=torch.float64)
    Bm = torch.randn(n, p, generator=g, dtype=torch.float64)
    P = lyapunov_P(A_c, torch.eye(n, dtype=torch.float64))
    return {"P": P, "B": Bm, "A_c": A_c}


def _signals():
    g = torch.Generator().manual_seed(2)
    Theta = torch.randn(B, m, p, generator=g, dtype=torch.float64)
    Phi = torch.randn(B, m, generator=g, dtype=torch.float64)
    e = torch.randn(B, n, generator=g, dtype=torch.float64)
    return Theta, Phi, e


def _rate(Gamma, terms, **kw):
    law = na.AdaptiveLaw(Gamma, terms, **kw).bind(_context(), {"e"}, m, p)
    Theta, Phi, e = _signals()
    return law.rate(Theta, Phi, {"e": e}), (Theta, Phi, e), law


def _loop_formula(Gamma_fn, body):
    """Independent per-member formula with numpy."""
    ctx = {k: v.numpy() for k, v in _context().items()}
    Theta, Phi, e = (v.numpy() for v in _signals())
    out = np.zeros_like(Theta)
    for b in range(B):
        out[b] = Gamma_fn(b) @ body(ctx, Theta[b], Phi[b], e[b])
    return out


G0 = 3.0


def test_gradient_term_is_gamma_phi_eT_P_B():
    r, *_ = _rate(G0, [na.Gradient()])
    ref = _loop_formula(lambda b: G0 * np.eye(m), lambda c, Th, Ph, e: np.outer(Ph, e @ c["P"] @ c["B"]))
    np.testing.assert_allclose(r.numpy(), ref, rtol=1e-12, atol=1e-12)


def test_sigma_term_is_minus_gamma_sigma_theta():
    r, *_ = _rate(G0, [na.SigmaModification(0.3)])
    ref = _loop_formula(lambda b: G0 * np.eye(m), lambda c, Th, Ph, e: -0.3 * Th)
    np.testing.assert_allclose(r.numpy(), ref, rtol=1e-12, atol=1e-12)


def test_emod_term_is_minus_gamma_mu_norm_ePB_theta():
    r, *_ = _rate(G0, [na.EModification(0.7)])
    ref = _loop_formula(lambda b: G0 * np.eye(m),
                        lambda c, Th, Ph, e: -0.7 * np.linalg.norm(e @ c["P"] @ c["B"]) * Th)
    np.testing.assert_allclose(r.numpy(), ref, rtol=1e-12, atol=1e-12)


def test_ocm_equals_nguyen_eq16_in_the_papers_sign_convention():
    # paper: dΘ/dt = −Γ Φ (e_Nᵀ P − ν Φᵀ Θ Bᵀ P A_c⁻¹) B with e_N = x_m − x = −e
    r, *_ = _rate(G0, [na.Gradient(), na.OptimalControlModification(0.25)])

    def body(c, Th, Ph, e):
        eN = -e
        row = eN @ c["P"] @ c["B"] - 0.25 * (Ph @ Th) @ c["B"].T @ c["P"] @ np.linalg.inv(c["A_c"]) @ c["B"]
        return -np.outer(Ph, row)

    np.testing.assert_allclose(r.numpy(), _loop_formula(lambda b: G0 * np.eye(m), body), rtol=1e-11, atol=1e-12)


def test_ocm_reduces_to_mrac_exactly_when_nu_is_zero():
    r0, *_ = _rate(G0, [na.Gradient(), na.OptimalControlModification(0.0)])
    r1, *_ = _rate(G0, [na.Gradient()])
    assert torch.equal(r0, r1)


def test_output_weighting_variants_eq35_and_eq36():
    R = np.array([[2.0, 0.5], [0.5, 1.0]])
    r, *_ = _rate(G0, [na.Gradient(), na.OptimalControlModification(0.1), na.OutputWeighting(R)])

    def body(c, Th, Ph, e):
        M = c["B"].T @ c["P"] @ np.linalg.inv(c["A_c"]) @ c["B"]
        return np.outer(Ph, e @ c["P"] @ c["B"] + 0.1 * (Ph @ Th) @ M - (Ph @ Th) @ R)

    np.testing.assert_allclose(r.numpy(), _loop_formula(lambda b: G0 * np.eye(m), body), rtol=1e-11, atol=1e-12)


def test_ocm_damping_matrix_has_negative_definite_symmetric_part():
    c = _context()
    M = c["B"].T @ c["P"] @ torch.linalg.solve(c["A_c"], c["B"])
    assert torch.linalg.eigvalsh(0.5 * (M + M.T)).max().item() < 0


def test_matrix_and_per_member_gamma():
    g = torch.Generator().manual_seed(3)
    L = torch.randn(m, m, generator=g, dtype=torch.float64)
    G = L @ L.T + m * torch.eye(m, dtype=torch.float64)
    r, *_ = _rate(G, [na.Gradient(), na.SigmaModification(0.1)])
    ref = _loop_formula(lambda b: G.numpy(), lambda c, Th, Ph, e: np.outer(Ph, e @ c["P"] @ c["B"]) - 0.1 * Th)
    np.testing.assert_allclose(r.numpy(), ref, rtol=1e-11, atol=1e-12)
    gm = [1.0, 2.0, 3.0, 4.0]
    r, *_ = _rate(gm, [na.Gradient()])
    ref = _loop_formula(lambda b: gm[b] * np.eye(m), lambda c, Th, Ph, e: np.outer(Ph, e @ c["P"] @ c["B"]))
    np.testing.assert_allclose(r.numpy(), ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("Gamma", [0.0, -1.0, [[1.0, 2.0], [2.0, 1.0]], [[1.0, 0.1], [0.0, 1.0]], [1.0, -2.0]])
def test_non_positive_definite_gamma_is_rejected(Gamma):
    with pytest.raises(na.ConfigError, match="law.Gamma"):
        na.AdaptiveLaw(Gamma, [na.Gradient()])


def test_gamma_shape_must_match_the_feature_count():
    law = na.AdaptiveLaw(torch.eye(m + 1, dtype=torch.float64), [na.Gradient()])
    with pytest.raises(na.ConfigError, match="law.Gamma"):
        law.bind(_context(), {"e"}, m, p)


@pytest.mark.parametrize("term,field", [(lambda: na.SigmaModification(-0.1), "sigma"),
                                        (lambda: na.EModification(-1.0), "mu"),
                                        (lambda: na.OptimalControlModification(-0.5), "nu")])
def test_negative_modification_gains_are_rejected(term, field):
    with pytest.raises(na.ConfigError, match=field):
        term()


def test_term_needing_missing_context_fails_at_bind():
    law = na.AdaptiveLaw(1.0, [na.Gradient(), na.OptimalControlModification(0.1)])
    with pytest.raises(na.BuildError, match="A_c"):
        law.bind({"P": torch.eye(n, dtype=torch.float64), "B": torch.ones(n, p, dtype=torch.float64)}, {"e"}, m, p)


def test_dead_zone_switches_adaptation_off_inside_e0():
    Theta, Phi, e = _signals()
    en = torch.linalg.vector_norm(e, dim=1)
    e0 = float(en.median())
    law = na.AdaptiveLaw(G0, [na.Gradient()], dead_zone=na.DeadZone(e0)).bind(_context(), {"e"}, m, p)
    plain = na.AdaptiveLaw(G0, [na.Gradient()]).bind(_context(), {"e"}, m, p)
    r, r0 = law.rate(Theta, Phi, {"e": e}), plain.rate(Theta, Phi, {"e": e})
    for b in range(B):
        if en[b] <= e0:
            assert r[b].abs().max() == 0
        else:
            assert torch.equal(r[b], r0[b])


@pytest.mark.slow  # over 10 s
@pytest.mark.parametrize("proj", [na.NormBallProjection(0.5), na.BoxProjection(-0.3, 0.3)])
def test_projection_keeps_theta_in_its_set_for_a_run_that_would_leave_it(proj):
    def run(projection):
        law = na.AdaptiveLaw(200.0, [na.Gradient()], projection=projection)
        net = na.GaussianRBF.grid([-2, -2], [2, 2], 5, width=0.8)
        loop = na.ClosedLoop(na.WingRock(), na.MRAC(net, law), reference=na.SumOfSines([1.0, 0.5], [0.5, 1.3]),
                             ref_model=na.ReferenceModel.second_order(1.0, 0.707))
        return loop.simulate(3.0, 1e-3, record_every=1, record=["ctrl.Theta"])

    free = run(None).trajectory["ctrl.Theta"]
    assert not proj.contains(torch.as_tensor(free.reshape(-1, 26, 1))).all(), "the test run must leave the set"
    kept = run(proj).trajectory["ctrl.Theta"]
    assert proj.contains(torch.as_tensor(kept.reshape(-1, 26, 1)), tol=1e-12).all()


def test_norm_ball_projection_never_points_outward_on_the_boundary():
    proj = na.NormBallProjection(1.0, eps=0.2)
    g = torch.Generator().manual_seed(5)
    Theta = torch.randn(B, m, p, generator=g, dtype=torch.float64)
    Theta = Theta / torch.linalg.vector_norm(Theta, dim=1, keepdim=True)  # on the surface
    rate = torch.randn(B, m, p, generator=g, dtype=torch.float64)
    out = proj(Theta, rate, lambda Y: 2.0 * Y)
    radial = (Theta * out).sum(1)
    assert (radial <= 1e-12).all()


def test_exact_update_matches_fine_explicit_integration_of_the_law():
    """With e and Φ frozen, the exact update over Δt equals RK4 of dΘ/dt over Δt with tiny steps."""
    law_x = na.AdaptiveLaw(50.0, [na.Gradient(), na.OptimalControlModification(0.4), na.OutputWeighting(0.3)],
                           exact=True).bind(_context(), {"e"}, m, p)
    law_f = na.AdaptiveLaw(50.0, [na.Gradient(), na.OptimalControlModification(0.4), na.OutputWeighting(0.3)]
                           ).bind(_context(), {"e"}, m, p)
    Theta, Phi, e = _signals()
    dt = 0.05
    exact = law_x.exact_update(Theta, Phi, {"e": e}, dt)
    f = lambda Th: law_f.full_rate(Th, Phi, {"e": e})  # noqa: E731
    Th = Theta.clone()
    h = dt / 4000
    for _ in range(4000):
        k1 = f(Th); k2 = f(Th + h / 2 * k1); k3 = f(Th + h / 2 * k2); k4 = f(Th + h * k3)  # noqa: E702
        Th = Th + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert (exact - Th).abs().max().item() < 1e-9 * max(1.0, Th.abs().max().item())


@pytest.mark.slow  # over 10 s
def test_exact_update_is_stable_where_explicit_rk4_is_not():
    """Scalar E1 plant at Γ = 1e5, ν = 0.5, Δt = 1e-4: RK4 on OCM's damping diverges, the exact update does not
    (nguyen_ocm.md §2.5)."""
    def run(exact):
        plant = na.ScalarUncertain(1.0, 1.0, 2.0, x0=[0.0])
        law = na.AdaptiveLaw(1e5, [na.Gradient(), na.OptimalControlModification(0.5, exact=exact)])
        loop = na.ClosedLoop(plant, na.MRAC(na.PlantRegressor(plant), law), reference=na.SquareWave(1.0, 10.0),
                             ref_model=na.ReferenceModel.first_order(-1.0, 1.0))
        return loop.simulate(1.1, 1e-4, delay=0.0, bound=1e3, record_every=100)

    assert run(False).diverged[0]  # at t = 0.926 s
    ok = run(True)
    assert not ok.diverged[0]
    # Γ → ∞ limit (nguyen_ocm.md §3.2): Θᵀφ = e/ν, so dx/dt = −x + 2 x_m + r for ν = 0.5, and from rest with
    # r = 1: e(t) = 2 (1 − e^{−t}) − 2 t e^{−t}
    t = 1.1
    assert abs(ok.trajectory["e"][-1, 0, 0] - (2 * (1 - np.exp(-t)) - 2 * t * np.exp(-t))) < 2e-3


@pytest.mark.slow  # over 10 s
def test_mrac_lyapunov_function_is_non_increasing_with_exact_regressor():
    """Wing rock, features = Δ's regressor, plain gradient law: V = eᵀPe + tr(Θ̃ᵀΓ⁻¹Θ̃) obeys
    dV/dt = −eᵀQe exactly (Q = I), so V is non-increasing, V(0) − V(T) = ∫ eᵀe dt, and e → 0."""
    Gamma = 10.0
    plant = na.WingRock(x0=[1.0, 0.0])
    law = na.AdaptiveLaw(Gamma, [na.Gradient()])
    ctrl = na.MRAC(na.PlantRegressor(plant), law)
    loop = na.ClosedLoop(plant, ctrl, reference=na.SumOfSines([1.0, 0.5], [0.5, 1.3]),
                         ref_model=na.ReferenceModel.second_order(1.0, 0.707))
    dt = 2e-3
    res = loop.simulate(40.0, dt, record_every=1, record=["ctrl.Theta"])
    e = res.trajectory["e"][:, 0]
    Tt = res.trajectory["ctrl.Theta"][:, 0] - plant.W_true.numpy()[None]
    P = ctrl.P.numpy()
    V = np.einsum("ti,ij,tj->t", e, P, e) + (Tt ** 2).sum((1, 2)) / Gamma
    assert np.diff(V).max() <= 1e-10 * V[0], np.diff(V).max()
    ee = (e ** 2).sum(1)
    integral = dt * (ee[1:-1].sum() + 0.5 * (ee[0] + ee[-1]))  # trapezoid
    assert abs((V[0] - V[-1]) - integral) < 1e-5 * V[0], (V[0] - V[-1], integral)
    m = res.metrics()
    first = np.sqrt(ee[: len(ee) // 8].mean())
    assert m["rms_error_final"][0] < 0.1 * first, (m["rms_error_final"][0], first)


@pytest.mark.slow  # over 10 s
def test_exact_mode_leaves_undamped_members_to_the_explicit_integrator():
    """Per-member ν = [0, 0.02] with exact=True: the ν = 0 member is standard MRAC integrated by RK4 (to rounding),
    and the OCM member agrees with explicit RK4 where RK4 is stable."""
    def run(nu, exact):
        net = na.GaussianRBF.grid([-2, -2], [2, 2], 5, width=0.8)
        law = na.AdaptiveLaw(1e3, [na.Gradient(), na.OptimalControlModification(nu, exact=exact)])
        loop = na.ClosedLoop(na.WingRock(x0=[0.0, 0.0]), na.MRAC(net, law), reference=na.SumOfSines([1.0, 0.5], [0.5, 1.3]),
                             ref_model=na.ReferenceModel.second_order(1.0, 0.707))
        return loop.simulate(1.0, 1e-3, batch=len(nu))

    mixed = run([0.0, 0.02], True)
    mrac = run([0.0], False)
    ocm = run([0.02], False)
    assert (mixed.final_state["ctrl.Theta"][0] - mrac.final_state["ctrl.Theta"][0]).abs().max().item() < 1e-12
    d = (mixed.final_state["ctrl.Theta"][1] - ocm.final_state["ctrl.Theta"][0]).abs().max().item()
    assert d < 1e-3 * ocm.final_state["ctrl.Theta"][0].abs().max().item(), d
