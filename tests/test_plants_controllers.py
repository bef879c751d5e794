"""Plants, reference commands and models, linear design helpers, MRAC wiring."""
import math

import numpy as np
import pytest
import scipy.linalg
import torch

import neuroadapt as na
from neuroadapt.controllers import lqr, lyapunov_P, model_matching_gains

f64 = torch.float64


def test_lqr_gain_matches_scipy_are():
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -0.5]])
    B = np.array([[0.0], [0.5], [1.0]])
    Q, R = np.diag([1.0, 2.0, 3.0]), np.array([[0.7]])
    K, P = lqr(A, B, Q, R)
    Pref = scipy.linalg.solve_continuous_are(A, B, Q, R)
    np.testing.assert_allclose(P.numpy(), Pref, rtol=1e-10)
    np.testing.assert_allclose(K.numpy(), np.linalg.solve(R, B.T @ Pref), rtol=1e-10)
    # the ARE residual vanishes and the closed loop is stable
    res = A.T @ Pref + Pref @ A - Pref @ B @ np.linalg.solve(R, B.T) @ Pref + Q
    assert np.abs(res).max() < 1e-9
    assert np.linalg.eigvals(A - B @ K.numpy()).real.max() < 0


def test_lyapunov_P_solves_the_lyapunov_equation():
    A_m = torch.tensor([[0.0, 1.0], [-1.0, -1.414]], dtype=f64)
    Q = torch.tensor([[2.0, 0.3], [0.3, 1.0]], dtype=f64)
    P = lyapunov_P(A_m, Q)
    assert (A_m.T @ P + P @ A_m + Q).abs().max() < 1e-12
    assert torch.linalg.eigvalsh(P).min() > 0
    assert torch.equal(P, P.T)


def test_lyapunov_P_rejects_a_non_hurwitz_matrix():
    with pytest.raises(na.ConfigError, match="Hurwitz"):
        lyapunov_P([[0.0, 1.0], [1.0, -1.0]])


def test_reference_model_rejects_a_non_hurwitz_A_m():
    with pytest.raises(na.ConfigError, match="ref_model.A_m"):
        na.ReferenceModel([[0.0, 1.0], [1.0, 0.5]], [0.0, 1.0])


def test_second_order_reference_model_matches_closed_form_step_response():
    wn, z = 2.0, 0.5
    ref = na.ReferenceModel.second_order(wn, z)

    class Null(na.Controller):
        def output(self, t, s, sig):
            return {"u": torch.zeros(1, 1, dtype=f64)}

    loop = na.ClosedLoop(na.LinearPlant([[-1.0]], [[1.0]], x0=[0.0]), Null(), reference=na.Step(1.0), ref_model=ref)
    res = loop.simulate(3.0, 1e-3)
    wd = wn * math.sqrt(1 - z * z)
    t = 3.0
    y = 1 - math.exp(-z * wn * t) * (math.cos(wd * t) + z / math.sqrt(1 - z * z) * math.sin(wd * t))
    assert abs(res.final_state["ref.x_m"][0, 0].item() - y) < 1e-10


def test_wing_rock_uncertainty_matches_its_formula():
    W = torch.tensor(na.WingRock.W_DEFAULT, dtype=f64)
    x = torch.tensor([[0.3, -0.7], [-1.2, 0.4]], dtype=f64)
    plant = na.WingRock()
    x1, x2 = x[:, 0], x[:, 1]
    ref = W[0] + W[1] * x1 + W[2] * x2 + W[3] * x1.abs() * x2 + W[4] * x2.abs() * x2 + W[5] * x1 ** 3
    assert torch.allclose(plant.delta(x)[:, 0], ref, atol=1e-15)
    dx = plant.f(torch.zeros((), dtype=f64), x, torch.tensor([[0.5], [0.1]], dtype=f64))
    assert torch.allclose(dx[:, 0], x2) and torch.allclose(dx[:, 1], torch.tensor([0.5, 0.1], dtype=f64) + ref)


def test_linearize_by_torch_func_matches_hand_jacobians():
    pend = na.DampedPendulum(m=2.0, l=0.5, c=0.3, g=9.81)
    A, B = pend.linearize([0.4, 0.1], [0.0])
    ml2 = 2.0 * 0.25
    A_ref = torch.tensor([[0.0, 1.0], [-(9.81 / 0.5) * math.cos(0.4), -0.3 / ml2]], dtype=f64)
    assert torch.allclose(A, A_ref, atol=1e-12)
    assert torch.allclose(B, torch.tensor([[0.0], [1.0 / ml2]], dtype=f64), atol=1e-12)
    # wing rock at the origin: ∂Δ/∂x = [W1, W2] (the |·| terms have zero derivative there)
    A, B = na.WingRock().linearize([0.0, 0.0], [0.0])
    W = na.WingRock.W_DEFAULT
    assert torch.allclose(A, torch.tensor([[0.0, 1.0], [W[1], W[2]]], dtype=f64), atol=1e-12)


def test_stribeck_friction_matches_its_model_and_opposes_motion():
    plant = na.StribeckMass()
    v = torch.tensor([-0.1, -0.01, 0.01, 0.018, 0.5], dtype=f64)
    F = plant.friction(v)
    ref = torch.sign(v) * (1.0 + 0.5 * torch.exp(-(v / 0.018) ** 2)) + 0.4 * v
    assert torch.allclose(F, ref, atol=1e-15)
    x = torch.stack([torch.zeros_like(v), v], 1)
    acc = plant.f(torch.zeros((), dtype=f64), x, torch.zeros(5, 1, dtype=f64))[:, 1]
    assert (acc * v < 0).all()  # s_F = -1: friction decelerates


def test_scalar_uncertain_plant_is_nguyen_e1():
    p = na.ScalarUncertain(a=1.0, b=1.0, theta_true=2.0)
    x = torch.tensor([[0.5]], dtype=f64)
    u = torch.tensor([[0.2]], dtype=f64)
    assert abs(p.f(torch.zeros((), dtype=f64), x, u).item() - (0.5 + (0.2 + 2.0 * 0.5))) < 1e-15


@pytest.mark.parametrize("cmd,t,expected", [
    (na.Step(2.0, t0=1.0), [0.5, 1.0, 3.0], [0.0, 2.0, 2.0]),
    (na.FilteredStep(1.0, tau=0.5), [0.0, 0.5], [0.0, 1 - math.exp(-1.0)]),
    (na.Sine(1.5, omega=2.0), [0.3], [1.5 * math.sin(0.6)]),
    (na.SumOfSines([1.0, 0.5], [0.5, 1.3]), [2.0], [math.sin(1.0) + 0.5 * math.sin(2.6)]),
    (na.Doublet(1.0, t0=1.0, width=2.0), [0.5, 1.5, 3.5, 5.5], [0.0, 1.0, -1.0, 0.0]),
    (na.SquareWave(1.0, period=10.0), [0.0, 4.9, 5.1, 12.0], [1.0, 1.0, -1.0, 1.0]),
])
def test_reference_commands(cmd, t, expected):
    got = [cmd(torch.tensor(tt, dtype=f64)).reshape(-1)[0].item() for tt in t]
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_model_matching_gains_for_wing_rock():
    A = torch.tensor([[0.0, 1.0], [0.0, 0.0]], dtype=f64)
    B = torch.tensor([[0.0], [1.0]], dtype=f64)
    wn, z = 1.0, 0.707
    ref = na.ReferenceModel.second_order(wn, z)
    K_x, K_r = model_matching_gains(A, B, ref.A_m, ref.B_m)
    assert torch.allclose(K_x, torch.tensor([[wn ** 2, 2 * z * wn]], dtype=f64))
    assert torch.allclose(K_r, torch.tensor([[wn ** 2]], dtype=f64))


def test_unmatchable_reference_model_is_a_build_error():
    plant = na.WingRock()
    ref = na.ReferenceModel([[-1.0, 0.0], [0.0, -2.0]], [[1.0], [1.0]])  # acts on x1' directly: not matchable
    with pytest.raises(na.BuildError, match="not matchable"):
        na.ClosedLoop(plant, na.MRAC(na.PlantRegressor(plant), na.AdaptiveLaw(1.0, [na.Gradient()])),
                      reference=na.Step(), ref_model=ref)


def test_network_input_size_must_match_the_plant_state():
    net = na.GaussianRBF.grid([-1, -1, -1], [1, 1, 1], 3)
    with pytest.raises(na.ConfigError, match="network input size 3 != plant state size 2"):
        na.ClosedLoop(na.WingRock(), na.MRAC(net, na.AdaptiveLaw(1.0, [na.Gradient()])), reference=na.Step(),
                      ref_model=na.ReferenceModel.second_order())


def test_rbf_features_match_the_gaussian_formula():
    net = na.GaussianRBF.grid([-2, -2], [2, 2], 7, width=0.8, bias=True)
    assert net.n_features == 50
    x = torch.tensor([[0.3, -1.1]], dtype=f64)
    phi = net.features(x)[0]
    c = net.centres
    ref = torch.exp(-((x - c) ** 2).sum(1) / (2 * 0.8 ** 2))
    assert torch.allclose(phi[:49], ref, atol=1e-14) and phi[49] == 1.0


def test_lqr_controller_regulates_the_linearised_pendulum():
    pend = na.DampedPendulum(x0=[0.05, 0.0])
    ctrl = na.LQRController(Q=np.eye(2), R=[[1.0]])
    loop = na.ClosedLoop(pend, ctrl)
    res = loop.simulate(5.0, 1e-2)
    A, B = pend.linearize()
    Acl = (A - B @ ctrl.K).numpy()
    assert np.linalg.eigvals(Acl).real.max() < 0
    x_lin = scipy.linalg.expm(Acl * 5.0) @ np.array([0.05, 0.0])
    # small angle: the nonlinear loop follows the linear closed-loop prediction to within sin's curvature
    assert np.abs(res.final_state["plant.x"][0].numpy() - x_lin).max() < 1e-3 * 0.05


def test_pid_tracks_a_step_with_zero_steady_state_error():
    plant = na.LinearPlant([[0.0, 1.0], [-1.0, -1.0]], [[0.0], [1.0]], C=[[1.0, 0.0]], x0=[0.0, 0.0])
    loop = na.ClosedLoop(plant, na.PID(Kp=4.0, Ki=2.0, Kd=1.0), reference=na.Step(1.0))
    res = loop.simulate(20.0, 1e-2)
    assert abs(res.trajectory["e"][-1, 0, 0]) < 1e-3
