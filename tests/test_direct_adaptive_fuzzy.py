"""Direct adaptive fuzzy controller (ordonez_passino_mimo_fuzzy.md §2), normal-form plants, two-link robot."""
import math

import numpy as np
import pytest
import torch

from neuroadapt.approximators import FuzzyBasis, TakagiSugeno
from neuroadapt.controllers.direct_adaptive_fuzzy import DirectAdaptiveFuzzy, check_p3, spooner_passino
from neuroadapt.controllers.robot_baselines import ComputedTorque
from neuroadapt.errors import BuildError, ConfigError
from neuroadapt.plants.mimo_examples import NormalFormPlant
from neuroadapt.plants.two_link_robot import TwoLinkRobot
from neuroadapt.reference.analytic import AnalyticSines
from neuroadapt.sim.loop import ClosedLoop
from papers_repro.ordonez2001 import claims as od
from papers_repro.ordonez2001.blocks import MimoToy, SisoNormalForm

D64 = torch.float64


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_reference_derivatives_match_finite_differences():
    r = AnalyticSines([1.0, 0.5], [1.3, 0.5], [0.2, math.pi / 2], offset=[0.1, 0.0])
    t = torch.tensor(0.77, dtype=D64)
    h = 1e-5
    d = r.derivatives(t, 3)
    fd = (r.derivatives(t + h, 3) - r.derivatives(t - h, 3)) / (2 * h)
    assert torch.allclose(d[..., 1:], fd[..., :-1], atol=1e-8)
    assert torch.allclose(r(t), d[..., 0])


def test_update_law_and_control_term_by_term_on_random_tensors():
    """Θ̇ = Q ζ Sᵀ and U = −Θᵀζ − D sat(S/ε) − ½ b_d S, each term rebuilt from its equation (MIMO §3.2)."""
    g = torch.Generator().manual_seed(3)
    net = od.mimo_network()
    m = net.n_features
    A = torch.randn(m, m, generator=g, dtype=D64)
    Q = A @ A.T / m + 0.5 * torch.eye(m, dtype=D64)
    lam, eta, D, eps = 1.7, 2.3, 0.3, 0.05
    ctrl = DirectAdaptiveFuzzy(net, Q=Q, D=D, epsilon=eps, lam=lam, eta=eta, b_d="plant")
    plant = MimoToy()
    ref = AnalyticSines([1.0, 1.0], [1.0, 0.5], [0.0, math.pi / 2])
    ClosedLoop(plant, ctrl, reference=ref)
    B = 6
    x = torch.randn(B, 4, generator=g, dtype=D64)
    Theta = torch.randn(B, m, 2, generator=g, dtype=D64)
    t = torch.tensor(1.234, dtype=D64)
    sig = {"t": t, "x": x, "r": ref(t)}
    out = ctrl.output(t, {"Theta": Theta}, sig)
    # independent reconstruction
    rd = ref.derivatives(t, 2)[0]  # (2, 3)
    e = torch.stack([x[:, 0] - rd[0, 0], x[:, 2] - rd[1, 0]], 1)
    ed = torch.stack([x[:, 1] - rd[0, 1], x[:, 3] - rd[1, 1]], 1)
    S = ed + lam * e
    nu = rd[:, 2] - eta * S - lam * ed
    zeta = net.features(torch.cat([x, nu], 1))
    bd = 2.0 * torch.maximum(x[:, 1].abs(), x[:, 3].abs())
    u = -torch.einsum("bm,bmp->bp", zeta, Theta) - D * (S / eps).clamp(-1, 1) - 0.5 * bd[:, None] * S
    assert torch.allclose(out["e"], e, atol=1e-14)
    assert torch.allclose(out["e_s"], S, atol=1e-14)
    assert torch.allclose(out["nu"], nu, atol=1e-13)
    assert torch.allclose(out["zeta"], zeta, atol=1e-14)
    assert torch.allclose(out["u"], u, atol=1e-12)
    rate = ctrl.derivative(t, {"Theta": Theta}, {**sig, **out})["Theta"]
    expect = torch.einsum("ij,bj,bp->bip", Q, zeta, S)
    assert torch.allclose(rate, expect, atol=1e-12)
    # the per-member switches multiply exactly those terms
    ctrl2 = DirectAdaptiveFuzzy(net, Q=Q, D=D, epsilon=eps, lam=lam, eta=eta, b_d="plant",
                                use_Us=[1, 0, 1, 0, 1, 0], learn=[0, 1, 1, 0, 0, 1])
    ClosedLoop(MimoToy(), ctrl2, reference=ref)
    out2 = ctrl2.output(t, {"Theta": Theta}, sig)
    rate2 = ctrl2.derivative(t, {"Theta": Theta}, {**sig, **out2})["Theta"]
    us = torch.tensor([1, 0, 1, 0, 1, 0], dtype=D64)[:, None]
    ln = torch.tensor([0, 1, 1, 0, 0, 1], dtype=D64)[:, None, None]
    assert torch.allclose(out2["u"], -torch.einsum("bm,bmp->bp", zeta, Theta) + us * (u + torch.einsum(
        "bm,bmp->bp", zeta, Theta)), atol=1e-12)
    assert torch.allclose(rate2, ln * expect, atol=1e-12)


@pytest.mark.parametrize("plant_kind", ["siso", "mimo", "robot"])
def test_filtered_error_identity_Sdot_equals_minus_eta_S_plus_B_times_U_minus_Ustar(plant_kind):
    g = torch.Generator().manual_seed(5)
    if plant_kind == "siso":
        loop = od.siso_loop()
    elif plant_kind == "mimo":
        loop = od.mimo_loop()
    else:
        loop = od.robot_loop()
    ctrl, plant = loop.controller, loop.plant
    p = plant.n_inputs
    N = 200
    x = 2.0 * torch.randn(N, plant.n_states, generator=g, dtype=D64)
    u = 5.0 * torch.randn(N, p, generator=g, dtype=D64)
    t = 30.0 * torch.rand(N, 1, generator=g, dtype=D64)
    rd = loop.reference.derivatives(t, 2)  # (N, p, 3)
    ts = ctrl.tracking_signals(x, rd)
    dx = plant.f(t, x, u)
    lam = ctrl.filter_coeffs[0][0]
    Sdot = torch.stack([(dx[:, ch[1]] - rd[:, i, 2]) + lam * (dx[:, ch[0]] - rd[:, i, 1])
                        for i, ch in enumerate(plant.output_states)], 1)
    _, Bm = plant.io_model(x)
    rhs = -ctrl.eta.reshape(-1)[0] * ts["e_s"] + torch.einsum("bij,bj->bi", Bm, u - plant.ideal_control(x, ts["nu"]))
    assert (Sdot - rhs).abs().max().item() < 1e-9


class _ExactMimo(NormalFormPlant):
    """Relative degree (2, 2), constant SPD B, A(X) = Ξ(x1, x3)ᵀ a: U* lies exactly in span(ζ)."""

    n_states, n_inputs, n_outputs = 4, 2, 2
    relative_degree = [2, 2]
    output_states = [[0, 1], [2, 3]]

    def __init__(self, prem, a, Bmat):
        super().__init__([0.5, 0.0, -0.3, 0.2])
        self.prem, self.a, self.Bmat = prem, a, Bmat

    def io_model(self, x):
        xi = self.prem.features(torch.cat([x, torch.zeros_like(x[:, :2])], 1))
        return xi @ self.a, self.Bmat.expand(x.shape[0], 2, 2)

    def b_d(self, x):
        return torch.zeros_like(x[:, 0])


def _exact_mimo_setup(use_Us):
    prem = FuzzyBasis.grid([-2.0, -2.0], [2.0, 2.0], 3, width=1.0, inputs=[0, 2], n_inputs=6)
    net = TakagiSugeno(prem, z="linear", z_inputs=[4, 5], n_inputs=6)  # z = [1, ν1, ν2]
    g = torch.Generator().manual_seed(11)
    a = torch.randn(9, 2, generator=g, dtype=D64)
    Bmat = torch.tensor([[1.5, 0.4], [0.4, 0.9]], dtype=D64)
    Binv = torch.linalg.inv(Bmat)
    plant = _ExactMimo(prem, a, Bmat)
    q, eta = 5.0, 2.0
    ctrl = DirectAdaptiveFuzzy(net, Q=q, D=0.3, epsilon=0.05, lam=2.0, eta=eta, b_d="plant", use_Us=use_Us)
    loop = ClosedLoop(plant, ctrl, reference=AnalyticSines([1.0, 0.5], [1.0, 0.7], [0.0, 1.0]))
    # U* = B⁻¹(−Ξᵀa + ν): rule r consequents (sheet sign) [−B⁻¹a_r, B⁻¹]; framework Θ* = −θ*
    th = torch.zeros(9, 3, 2, dtype=D64)
    th[:, 0, :] = -(a @ Binv.T)
    th[:, 1, :] = Binv[:, 0]
    th[:, 2, :] = Binv[:, 1]
    return loop, -th.reshape(27, 2), Binv, q, eta


@pytest.mark.slow  # over 10 s
@pytest.mark.parametrize("use_Us", [False, True])
def test_lyapunov_derivative_along_mimo_trajectory_obeys_the_sheet_bound(use_Us):
    """V = ½SᵀB⁻¹S + ½‖Θ−Θ*‖²/q: V̇ = −ηSᵀB⁻¹S without U_s, ≤ −ηSᵀB⁻¹S with it (sheet §2.5)."""
    loop, Theta_star, Binv, q, eta = _exact_mimo_setup(use_Us)
    dt = 2e-3
    res = loop.simulate(4.0, dt, batch=1, record=["ctrl.Theta"])
    S = torch.as_tensor(res.trajectory["e_s"][:, 0])
    Th = torch.as_tensor(res.trajectory["ctrl.Theta"][:, 0])
    V = 0.5 * torch.einsum("ki,ij,kj->k", S, Binv, S) + 0.5 * ((Th - Theta_star) ** 2).sum((1, 2)) / q
    W = eta * torch.einsum("ki,ij,kj->k", S, Binv, S)  # −bound on V̇
    Vdot = (V[2:] - V[:-2]) / (2 * dt)  # central differences at the interior samples
    assert V[0] > 0.1 and V[-1] < V[0]
    assert (V[1:] - V[:-1]).max().item() <= 1e-12  # non-increasing
    if not use_Us:
        np.testing.assert_allclose(Vdot.numpy(), -W[1:-1].numpy(), atol=2e-4 * W.max().item() + 1e-9)
    else:
        assert (Vdot + W[1:-1]).max().item() <= 2e-4 * W.max().item()
        # and U_s did strictly more work somewhere (outside the boundary layer)
        assert (Vdot + W[1:-1]).min().item() < -1e-3


def test_siso_specialisation_equals_independent_scalar_implementation_of_spooner_passino():
    """The p = 1 configuration against the SISO law written out in the sheet's signs (e = r − y)."""
    loop = od.siso_loop()
    dt, T = 5e-3, 2.0
    res = loop.simulate(T, dt, batch=1, record=["ctrl.Theta"])
    net = od.siso_network()
    Q, D, eps, lam, eta, beta0 = 20.0, 0.2, 0.02, 2.0, 2.0, 0.5

    def rhs(t, x, th):
        r, rdot, rdd = math.sin(t), math.cos(t), -math.sin(t)
        e, ed = r - x[0], rdot - x[1]  # sheet sign
        es = ed + lam * e
        nu = rdd + eta * es + lam * ed
        zeta = net.features(torch.tensor([[x[0], x[1], nu]], dtype=D64))[0]
        Bb = 0.5 * abs(x[1])
        u = float(th @ zeta) + D * max(-1.0, min(1.0, es / eps)) + Bb / (2 * beta0 ** 2) * es
        alpha = -math.sin(x[0]) - 0.5 * x[1] * abs(x[1])
        beta = 1.0 + 0.5 * math.cos(x[0])
        return np.array([x[1], alpha + beta * u]), (Q * zeta * es).numpy()

    x = np.array([0.5, 0.0])
    th = torch.zeros(100, dtype=D64)
    xs = [x.copy()]
    ths = [th.numpy().copy()]
    for k in range(int(round(T / dt))):
        t = k * dt
        k1x, k1t = rhs(t, x, th)
        k2x, k2t = rhs(t + dt / 2, x + dt / 2 * k1x, th + dt / 2 * torch.as_tensor(k1t))
        k3x, k3t = rhs(t + dt / 2, x + dt / 2 * k2x, th + dt / 2 * torch.as_tensor(k2t))
        k4x, k4t = rhs(t + dt, x + dt * k3x, th + dt * torch.as_tensor(k3t))
        x = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        th = th + dt / 6 * torch.as_tensor(k1t + 2 * k2t + 2 * k3t + k4t)
        xs.append(x.copy())
        ths.append(th.numpy().copy())
    xs, ths = np.array(xs), np.array(ths)
    np.testing.assert_allclose(res.trajectory["plant.x"][:, 0], xs, atol=1e-11)
    # framework Θ is the sheet's −θ
    np.testing.assert_allclose(res.trajectory["ctrl.Theta"][:, 0, :, 0], -ths, atol=1e-10)
    assert np.abs(ths[-1]).max() > 0.1  # it did adapt


def test_robot_mass_matrix_is_symmetric_positive_definite_and_Mdot_minus_2C_is_skew():
    rob = TwoLinkRobot()
    g = torch.Generator().manual_seed(2)
    q = 4 * torch.randn(500, 2, generator=g, dtype=D64)
    qd = 3 * torch.randn(500, 2, generator=g, dtype=D64)
    M = rob.mass_matrix(q)
    assert torch.allclose(M, M.transpose(1, 2))
    assert torch.linalg.eigvalsh(M).min().item() > 0.05
    Md = rob.mass_matrix_dot(q, qd)
    h = 1e-6
    fd = (rob.mass_matrix(q + h * qd) - rob.mass_matrix(q - h * qd)) / (2 * h)
    assert torch.allclose(Md, fd, atol=1e-7)
    N = Md - 2 * rob.coriolis_matrix(q, qd)
    assert torch.allclose(N, -N.transpose(1, 2), atol=1e-13)
    assert N.abs().max() > 0.1
    assert torch.allclose(torch.einsum("bij,bj->bi", rob.coriolis_matrix(q, qd), qd), rob.coriolis(q, qd), atol=1e-12)
    # P3 for the robot: B = M⁻¹ symmetric PD and b_d ≥ ‖d/dt M‖₂
    x = torch.stack([q[:, 0], qd[:, 0], q[:, 1], qd[:, 1]], 1)
    assert check_p3(rob, x) > 0
    assert (torch.linalg.matrix_norm(Md, ord=2) <= rob.b_d(x) + 1e-12).all()


def test_robot_power_balance_dE_dt_equals_qdot_dot_u():
    rob = TwoLinkRobot()
    g = torch.Generator().manual_seed(4)
    x = torch.randn(100, 4, generator=g, dtype=D64)
    u = 5 * torch.randn(100, 2, generator=g, dtype=D64)
    h = 1e-6
    dx = rob.f(0.0, x, u)
    dE = (rob.energy(x + h * dx) - rob.energy(x - h * dx)) / (2 * h)
    _, qd = rob.split(x)
    assert torch.allclose(dE, (qd * u).sum(1), atol=1e-6)


@pytest.mark.slow  # over 10 s
def test_computed_torque_on_the_exact_model_tracks_to_integration_accuracy():
    """Closed loop ë + 6ė + 9e = 0 exactly: e(t) = (e0 + (ė0 + 3e0) t) e^{−3t}; RK4 error shrinks like dt⁴."""
    errs = []
    for dt in (1e-2, 5e-3):
        loop = ClosedLoop(TwoLinkRobot(), ComputedTorque(9.0, 6.0), reference=od.robot_reference())
        res = loop.simulate(5.0, dt, batch=1)
        t = res.trajectory.t
        e0 = np.array([0.5, -0.5])
        ed0 = np.array([-1.0, 0.0])  # q̇(0) − q̇_d(0) = (0 − 1, 0 − 0)
        exact = (e0[None] + (ed0 + 3 * e0)[None] * t[:, None]) * np.exp(-3 * t)[:, None]
        errs.append(np.abs(res.trajectory["e"][:, 0] - exact).max())
    assert errs[1] < 1e-7
    assert 8 < errs[0] / errs[1] < 32


def test_p3_check_rejects_a_non_symmetric_input_matrix():
    class Skewed(MimoToy):
        def io_model(self, x):
            A, Bm = super().io_model(x)
            return A, Bm + torch.tensor([[0.0, 0.3], [0.0, 0.0]], dtype=D64)

    with pytest.raises(BuildError, match="P3"):
        ClosedLoop(Skewed(), DirectAdaptiveFuzzy(od.mimo_network()), reference=od.robot_reference())
    assert check_p3(MimoToy(), torch.randn(100, 4, dtype=D64)) >= 0.5 - 1e-12


def test_bad_configuration_names_the_field():
    net = od.mimo_network()
    with pytest.raises(ConfigError, match="controller.D"):
        DirectAdaptiveFuzzy(net, D=-1.0)
    with pytest.raises(ConfigError, match="controller.epsilon"):
        DirectAdaptiveFuzzy(net, epsilon=0.0)
    with pytest.raises(ConfigError, match="controller.use_Us"):
        DirectAdaptiveFuzzy(net, use_Us=[0.5])
    with pytest.raises(ConfigError, match="controller.network"):
        ClosedLoop(SisoNormalForm(), spooner_passino(net), reference=AnalyticSines())
    from neuroadapt.reference import Sine
    with pytest.raises(BuildError, match="derivatives"):
        ClosedLoop(MimoToy(), DirectAdaptiveFuzzy(net), reference=Sine(1.0, channels=2))


def test_per_member_switches_must_match_the_batch_size():
    loop = ClosedLoop(MimoToy(), DirectAdaptiveFuzzy(od.mimo_network(), use_Us=[1, 0, 1]),
                      reference=od.robot_reference())
    with pytest.raises(ConfigError, match="controller.use_Us"):
        loop.simulate(0.01, 0.005, batch=2)
