"""Tao (2001) §10.8: backstepping with f_s on BacksteppingARC, closed-loop identities, the wing-rock
MRAC behind a dead zone, and the tao2001 quick reproduction (exit code 0, JSON contract)."""
import io
import json
import os
import time

import numpy as np
import pytest
import torch
import yaml

from neuroadapt.controllers.tao_backstepping import SmoothModification, TaoBackstepping, f_s
from neuroadapt.repro import STATUSES, reproduce
from papers_repro.tao2001 import claims as tao2001
from papers_repro.tao2001.blocks import TaoExampleBackstepping

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHEET_IDS = ["C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8", "C9", "C10"]


def test_closed_loop_identities_hold_at_random_states():
    r = tao2001.identities(300, seed=3)
    assert r["z3"] <= 1e-9  # ż3 from the plant and α̇2 = (10.143) + β0 (u − u_d)
    assert r["error_model"] <= 1e-12  # u − u_d = (θ − θ*)ᵀω + d_n
    assert r["V"] <= 1e-9  # dV/dt along the loop = (10.147)
    assert r["dn_violations"] == 0 and r["dn_ratio"] <= 1.0
    assert r["Vdot_minus_z3b0dn_max"] <= 0.0  # dV/dt <= z3 β0 d_n
    assert r["fs_active_points"] > 0 and r["proj_active_points"] > 0  # f_s and the projection exercised


def test_f_s_is_zero_inside_the_ball_and_its_gradient_is_the_closed_form():
    M, f0, s0 = 2.0, 1.3, 0.7
    th = torch.tensor([[0.3, -0.4], [1.9, 0.1], [2.5, -1.0], [-3.0, 2.0]], dtype=torch.float64)
    val = f_s(th, M, f0, s0).reshape(-1)
    n = th.norm(dim=1)
    ref = torch.where(n > M, f0 * (1 - torch.exp(-s0 * (n - M) ** 2)), torch.zeros_like(n))
    assert torch.allclose(val, ref, atol=1e-15)
    g = torch.func.vmap(torch.func.grad(lambda t: f_s(t.unsqueeze(0), M, f0, s0).sum()))(th)
    closed = torch.where((n > M).unsqueeze(1), (2 * f0 * s0 * (n - M) * torch.exp(-s0 * (n - M) ** 2) / n)
                         .unsqueeze(1) * th, torch.zeros_like(th))
    assert torch.allclose(g, closed, atol=1e-14)
    # C¹ at the sphere: the gradient vanishes from both sides
    edge = torch.tensor([[M * 0.6, M * 0.8]], dtype=torch.float64)
    for s in (1 - 1e-7, 1 + 1e-7):
        ge = torch.func.grad(lambda t: f_s(t, M, f0, s0).sum())(edge * s)
        assert ge.abs().max().item() < 1e-6
    # the modification is f_s θ_s and the adaptation is Γ_s (τ − f_s θ_s) (10.142)
    m = SmoothModification(M, f0, s0)
    assert torch.allclose(m(th), val.unsqueeze(1) * th)


def test_first_virtual_control_and_its_partials_are_the_closed_forms():
    loop = tao2001.build_loop(["adaptive"], monitor=False)
    ctrl = loop.controller
    g = torch.Generator().manual_seed(0)
    x = torch.randn(50, 3, generator=g, dtype=torch.float64)
    th = torch.randn(50, 2, generator=g, dtype=torch.float64)
    t = torch.rand(50, generator=g, dtype=torch.float64) * 10
    Xd = torch.stack([torch.sin(t), torch.cos(t), -torch.sin(t), -torch.cos(t)], 1)
    with torch.no_grad():
        a1, _ = ctrl._alpha(1, x, th, Xd, t)
        # (10.134): α1 = −c1 z1 − θ_sᵀφ1 + ṙ with φ1 = (x1², 0)
        assert torch.allclose(a1, -2.0 * (x[:, 0] - Xd[:, 0]) - th[:, 0] * x[:, 0] ** 2 + Xd[:, 1])
        gx, gth = torch.func.grad(lambda a, b: ctrl._alpha(1, a, b, Xd, t)[0].sum(), argnums=(0, 1))(x, th)
    assert torch.allclose(gx[:, 0], -2.0 - 2 * th[:, 0] * x[:, 0])  # ∂α1/∂x1 = −c1 − θᵀφ1′
    assert torch.allclose(gth, -torch.stack([x[:, 0] ** 2, torch.zeros_like(t)], 1))  # ∂α1/∂θ_s = −φ1ᵀ


@pytest.mark.parametrize("per_member", [False, True])
def test_closed_form_partials_equal_the_torch_func_recursion(per_member):
    """partials="closed_form" (used by the long runs) is the same law as the torch.func recursion (§2.6)."""
    from neuroadapt.controllers.backstepping import BacksteppingARC
    B = 200
    g = torch.Generator().manual_seed(7 + per_member)
    kw = {}
    if per_member:  # per-member gains c and a full (non-diagonal) Γ_s
        A = torch.randn(B, 2, 2, generator=g, dtype=torch.float64)
        kw = {"Gamma_s": A @ A.transpose(1, 2) + 0.1 * torch.eye(2, dtype=torch.float64),
              "c": 0.5 + 3 * torch.rand(B, 3, generator=g, dtype=torch.float64)}
    loop = tao2001.build_loop(["adaptive"] * B, monitor=False, partials="closed_form", **kw)
    ctrl = loop.controller
    x = -2 + 4 * torch.rand(B, 3, generator=g, dtype=torch.float64)
    th = -3 + 6 * torch.rand(B, 2, generator=g, dtype=torch.float64)  # beyond M_s too: f_s and ∂f_s/∂θ_s act
    Xd = torch.randn(B, 4, generator=g, dtype=torch.float64)
    t = torch.rand(B, generator=g, dtype=torch.float64)
    with torch.no_grad():
        u0, a0 = BacksteppingARC.evaluate(ctrl, t, x, th, Xd)  # nested torch.func.grad
        u1, a1 = ctrl.evaluate(t, x, th, Xd)

    def rel(p, q):
        return float(((p - q).abs() / (1 + p.abs())).max())

    assert rel(u0, u1) < 1e-12
    for key in ("z", "tau", "dalpha_dx", "dalpha_dtheta", "dalpha_dxd", "pvec"):
        assert rel(a0[key], a1[key]) < 1e-12, key
    assert (f_s(th, 2.0, 1.0, 1.0) > 0).any()
    with torch.no_grad():  # and the controller state's rate
        assert rel(ctrl.theta_rate(th, a0["tau"]), ctrl.theta_rate(th, a1["tau"])) < 1e-12


@pytest.mark.slow  # over 10 s
def test_closed_form_and_autodiff_loops_give_the_same_trajectory():
    res = {}
    for mode in ("autodiff", "closed_form"):
        loop = tao2001.build_loop(list(tao2001.CONFIGS), partials=mode)
        res[mode] = tao2001.simulate(loop, 0.1, 1e-3, 4, record_every=1).trajectory
    for key in ("plant.x", "act0.theta", "ctrl.theta_hat", "u", "v", "act2.I"):
        assert np.abs(res["autodiff"][key] - res["closed_form"][key]).max() < 1e-12, key


def test_closed_form_partials_need_the_tao_example_plant():
    from neuroadapt.errors import BuildError, ConfigError
    from neuroadapt.plants import SemiStrictFeedbackPlant
    from neuroadapt.sim import ClosedLoop
    from neuroadapt.controllers.backstepping import SineWithDerivatives
    with pytest.raises(ConfigError):
        TaoExampleBackstepping(c=[2.0, 2.0, 2.0], Gamma_s=0.2, partials="symbolic")
    plant = SemiStrictFeedbackPlant(3, 2, [0.5, -1.0], lambda t, x: torch.zeros(x.shape[0], 3, 2, dtype=x.dtype))
    ctrl = TaoExampleBackstepping(c=[2.0, 2.0, 2.0], Gamma_s=0.2, partials="closed_form")
    with pytest.raises(BuildError, match="TaoExample"):
        ClosedLoop(plant, ctrl, reference=SineWithDerivatives(1.0, 1.0, order=3))


def test_controller_publishes_z3_beta0_and_declares_it():
    loop = tao2001.build_loop(["adaptive"], monitor=False)
    res = tao2001.simulate(loop, 0.05, 1e-3, 1, record_every=1)
    tr = res.trajectory
    x = tr["plant.x"][:, 0]
    beta0 = 1 + 0.5 * np.cos(x[:, 0])
    assert np.allclose(tr["dV_du"][:, 0, 0], tr["z"][:, 0, 2] * beta0)
    assert "dV_du" in TaoBackstepping.adaptation_signals
    assert loop.controller.modes == ["AC"] and loop.controller.beta is None  # no trajectory initialisation


def test_config_file_matches_the_module_defaults():
    with open(os.path.join(ROOT, "papers_repro", "tao2001", "config.yaml")) as fh:
        cfg = yaml.safe_load(fh)
    D = tao2001.DEFAULTS
    assert cfg["plant"]["theta"] == D["theta_s"] and cfg["plant"]["x0"] == D["x0"]
    c = cfg["controller"]
    assert c["c"] == D["c"] and c["Gamma_s"] == D["Gamma_s"] and c["M_s"] == D["M_s"]
    inv, dz = cfg["actuators"]
    assert inv["theta_a"] == D["theta_a"] and inv["theta_b"] == D["theta_b"] and inv["theta0"] == D["theta0"]
    assert inv["Gamma"] == D["Gamma"]
    assert {k: dz[k] for k in ("m_r", "b_r", "m_l", "b_l")} == D["dead_zone"]
    from neuroadapt.config import build
    for name in ("config.yaml", "wingrock_deadzone.yaml"):
        loop, kw = build(os.path.join(ROOT, "papers_repro", "tao2001", name))
        assert [type(a).__name__ for a in loop.actuators] == ["AdaptiveDeadZoneInverse", "DeadZone"]


def test_module_constants_are_read_from_the_config_file(tmp_path):
    with open(tao2001.CONFIG) as fh:
        cfg = yaml.safe_load(fh)
    cfg["controller"]["Gamma_s"] = 0.7
    cfg["actuators"][1]["b_l"] = -0.25
    cfg["sim"]["dt"] = 5e-4
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg))
    D = tao2001.example_settings(str(path))
    assert D["Gamma_s"] == 0.7 and D["dead_zone"]["b_l"] == -0.25 and D["dt"] == 5e-4
    assert all(tao2001.DEFAULTS[k] == v for k, v in tao2001.example_settings().items())


@pytest.mark.slow  # over 10 s
def test_adaptive_inverse_lowers_the_wing_rock_mrac_tracking_error_behind_a_dead_zone():
    out = tao2001.run_wing_rock(T=10.0, dt=2e-3, configs=("dead zone, no inverse", "dead zone, adaptive inverse",
                                                         "dead zone, exact inverse"))
    m = out["members"]
    none, ad, ex = (m[k]["rms_e1_last_quarter"] for k in ("dead zone, no inverse", "dead zone, adaptive inverse",
                                                          "dead zone, exact inverse"))
    assert not any(v["diverged"] for v in m.values())
    assert ad < none and ex < none
    th = out["trajectory"]["act0.theta"]
    assert ((th >= np.array(tao2001.DEFAULTS["theta_a"])) & (th <= np.array(tao2001.DEFAULTS["theta_b"]))).all()


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("tao2001")
    buf = io.StringIO()
    tic = time.process_time()  # CPU seconds: the budget, independent of other load on a shared machine
    code = reproduce("tao2001", quick=True, as_json=True, out_dir=str(out), progress=False, stream=buf)
    return code, buf.getvalue(), str(out), time.process_time() - tic


@pytest.mark.slow  # a reproduction's quick run
def test_quick_reproduction_exits_zero_with_the_json_contract(quick):
    code, text, out, cpu = quick
    assert code == 0, text
    obj = json.loads(text.strip().splitlines()[-1])
    assert obj["paper"] == "tao2001" and obj["mode"] == "quick"
    assert [c["id"] for c in obj["claims"]] == SHEET_IDS
    for c in obj["claims"]:
        assert set(c) == {"id", "claim", "paper_value", "measured", "status"}
        assert all(isinstance(v, str) for v in c.values())
        assert c["status"] in STATUSES and c["status"] != "FAIL", c
    status = {c["id"]: c["status"] for c in obj["claims"]}
    assert all(status[k] == "PASS" for k in ("C1", "C2", "C3", "C4", "C5"))
    assert all(status[k] == "FULL ONLY" for k in ("C6", "C7", "C8", "C9", "C10"))
    assert os.path.exists(os.path.join(out, "results", "tao2001_quick.json"))


def test_claims_from_missing_results_fail(tmp_path, monkeypatch):
    idn = tao2001.identities(50, seed=1)
    monkeypatch.setattr(tao2001, "identities", lambda n=2000, seed=0: idn)
    claims = tao2001.claims_from_results(str(tmp_path))
    assert [c.id for c in claims] == SHEET_IDS
    assert claims[0].status == "PASS"
    assert all(c.status == "FAIL" and "no results file" in c.measured for c in claims[1:])


def test_full_mode_step_and_workers_come_from_the_environment(monkeypatch):
    monkeypatch.setenv(tao2001.DT_ENV, "0.002")
    monkeypatch.setenv(tao2001.JOBS_ENV, "2")
    assert tao2001.full_dt() == 0.002 and tao2001._record_every(0.002) == 5 and tao2001.full_jobs() == 2
    monkeypatch.setenv(tao2001.DT_ENV, "1")
    with pytest.raises(ValueError):
        tao2001.full_dt()
    monkeypatch.delenv(tao2001.DT_ENV)
    assert tao2001.full_dt() == tao2001.DEFAULTS["dt"] and tao2001._record_every(1e-3) == 10
