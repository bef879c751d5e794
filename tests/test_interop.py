"""Interoperability: every adapter checked against the library it adapts (python-control, scipy, xarray,
pandas, gymnasium), plus the short displays of runs, loops and blocks."""
import copy
import json

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.signal
import torch

import neuroadapt as na
from neuroadapt.errors import BuildError, ConfigError
from neuroadapt.interop import MissingDependency, require
from neuroadapt.interop.control import NlsysPlant, plant_to_nlsys
from neuroadapt.sim import ClosedLoop

A2 = np.array([[0.0, 1.0], [-2.0, -0.3]])
B2 = np.array([[0.0], [1.0]])
C2 = np.array([[1.0, 0.5]])
TIGHT = {"method": "DOP853", "rtol": 1e-10, "atol": 1e-12}


class ConstantInput(na.Controller):
    """Open loop: ``u = u0`` (a step from t = 0), so python-control's interpolated input is exact."""

    def __init__(self, u0):
        super().__init__()
        self.register_buffer("u0", torch.as_tensor(np.atleast_1d(u0), dtype=torch.float64).reshape(1, -1))

    def output(self, t, s, sig):
        return {"u": self.u0.expand(sig["x"].shape[0], -1)}


def _open_loop(plant, u0, T=2.0, dt=1e-3, batch=1):
    return ClosedLoop(plant, ConstantInput(u0)).simulate(T, dt, batch=batch, compile=False)


# ============================================================================ python-control in
def test_from_ss_step_matches_control_forced_response():
    sys = control.ss(A2, B2, C2, 0.0)
    plant = na.LinearPlant.from_ss(sys, x0=[1.0, -0.5])
    res = _open_loop(plant, 0.7)
    t = res.trajectory.t
    ref = control.forced_response(sys, t, 0.7 * np.ones_like(t), X0=[1.0, -0.5], return_x=True)
    assert np.abs(res.trajectory["plant.x"][:, 0, :].T - ref.states).max() < 1e-10
    assert np.abs(res.trajectory["y"][:, 0, 0] - ref.outputs).max() < 1e-10


@pytest.mark.parametrize("make", [
    lambda: scipy.signal.StateSpace(A2, B2, C2, [[0.0]]),
    lambda: scipy.signal.lti([1.0, 2.0], [1.0, 0.3, 2.0]),
    lambda: control.tf([1.0, 2.0], [1.0, 0.3, 2.0]),
])
def test_from_ss_keeps_the_transfer_function_of_scipy_and_control_objects(make):
    sys = make()
    plant = na.LinearPlant.from_ss(sys)
    got = control.ss2tf(plant.A.numpy(), plant.B.numpy(), plant.C.numpy(), plant.D.numpy())
    want = control.tf(sys) if isinstance(sys, control.LTI) else control.ss2tf(*(sys.to_ss().A, sys.to_ss().B,
                                                                                  sys.to_ss().C, sys.to_ss().D))
    w = np.array([0.1, 1.0, 3.0])
    assert np.allclose(got(1j * w), want(1j * w), rtol=1e-12)


def test_zero_D_is_the_default_and_nonzero_D_is_refused_by_the_loop():
    p = na.LinearPlant(A2, B2, C2)
    assert p.D.shape == (1, 1) and float(p.D) == 0.0
    pd = na.LinearPlant.from_ss(control.ss(A2, B2, C2, 0.25))
    x, u = torch.tensor([[1.0, 2.0]], dtype=torch.float64), torch.tensor([[4.0]], dtype=torch.float64)
    assert float(pd.measure(0, x, u)) == pytest.approx(1.0 + 0.5 * 2.0 + 0.25 * 4.0)
    with pytest.raises(BuildError, match="plant.D"):
        ClosedLoop(pd, ConstantInput(1.0))


def test_from_ss_rejects_discrete_systems_and_other_objects():
    with pytest.raises(ConfigError, match="sys"):
        na.LinearPlant.from_ss(control.ss(A2, B2, C2, 0.0, 0.1))
    with pytest.raises(ConfigError, match="sys"):
        na.LinearPlant.from_ss(scipy.signal.dlti([1.0], [1.0, -0.5], dt=0.1))
    with pytest.raises(ConfigError, match="sys: expected"):
        na.LinearPlant.from_ss(A2)
    with pytest.raises(ConfigError, match="plant.D"):
        na.LinearPlant(A2, B2, C2, D=[[1.0, 2.0]])


def _vdp(mu=0.8):
    """Van der Pol oscillator with a force input; output the position plus a quarter of the velocity."""
    return control.nlsys(lambda t, x, u, p: [x[1], p["mu"] * (1 - x[0] ** 2) * x[1] - x[0] + u[0]],
                         lambda t, x, u, p: [x[0] + 0.25 * x[1]], states=2, inputs=1, outputs=1,
                         name="vdp", params={"mu": mu})


def test_nlsys_as_plant_matches_input_output_response_member_by_member():
    sys = _vdp()
    x0 = np.array([[1.0, 0.0], [-0.5, 1.5]])
    res = _open_loop(NlsysPlant(sys, x0=x0), 0.5, T=1.5, dt=2e-3, batch=2)
    t = res.trajectory.t
    for b in range(2):
        ref = control.input_output_response(sys, t, 0.5, x0[b], return_states=True, solve_ivp_kwargs=TIGHT)
        assert np.abs(res.trajectory["plant.x"][:, b, :].T - ref.states).max() < 1e-8
        assert np.abs(res.trajectory["y"][:, b, 0] - ref.outputs).max() < 1e-8


def test_nlsys_plant_linearizes_with_control_and_refuses_feedthrough_in_the_loop():
    A, Bm = NlsysPlant(_vdp(0.8)).linearize()
    assert np.allclose(A.numpy(), [[0.0, 1.0], [-1.0, 0.8]], atol=1e-6) and np.allclose(Bm.numpy(), [[0.0], [1.0]])
    ft = control.nlsys(lambda t, x, u, p: -x + u, lambda t, x, u, p: x + u, states=1, inputs=1, outputs=1)
    plant = NlsysPlant(ft, x0=[0.0])
    assert plant.feedthrough
    with pytest.raises(BuildError, match="feedthrough"):
        ClosedLoop(plant, ConstantInput(1.0))
    with pytest.raises(ConfigError, match="sys"):
        NlsysPlant(A2)


def test_plant_as_nlsys_matches_the_loop_and_keeps_D():
    plant = na.DampedPendulum(m=1.2, l=0.8, c=0.3, x0=(0.6, -0.2))
    res = _open_loop(plant, 0.4, T=1.5, dt=2e-3)
    t = res.trajectory.t
    sys = plant_to_nlsys(plant)
    ref = control.input_output_response(sys, t, 0.4, sys.params["x0"], return_states=True, solve_ivp_kwargs=TIGHT)
    assert np.abs(res.trajectory["plant.x"][:, 0, :].T - ref.states).max() < 1e-8
    # a linear plant with feedthrough: the nlsys output is C x + D u, as python-control's own ss
    lin = control.ss(A2, B2, C2, 0.25)
    nl = plant_to_nlsys(na.LinearPlant.from_ss(lin))
    t = np.linspace(0.0, 1.5, 76)
    u = np.sin(t)
    a = control.input_output_response(nl, t, u, [1.0, 0.0], solve_ivp_kwargs=TIGHT)
    b = control.input_output_response(lin, t, u, [1.0, 0.0], solve_ivp_kwargs=TIGHT)
    assert np.abs(a.outputs - b.outputs).max() < 1e-8
    lin_nl = control.linearize(nl, [0.0, 0.0], [0.0])
    assert np.allclose(lin_nl.A, A2) and np.allclose(lin_nl.D, [[0.25]])


# ============================================================================ python-control out
def _demo_run(T=0.05):
    from neuroadapt import runner

    cfg = copy.deepcopy(runner.DEMO_CONFIG)
    cfg["sim"].update(T=T, compile=False)
    return runner.execute(cfg)


@pytest.fixture(scope="module")
def demo():
    return _demo_run()


def test_to_timeresponse_has_members_as_traces_and_signal_names_as_labels(demo):
    _, res, _ = demo
    tr = res.trajectory
    r = tr.to_timeresponse(outputs=["x", "e"], states="plant.x", inputs="u_plant")
    assert isinstance(r, control.TimeResponseData)
    assert r.outputs.shape == (4, 2, 51) and r.states.shape == (2, 2, 51) and r.inputs.shape == (1, 2, 51)
    assert r.output_labels == ["x[0]", "x[1]", "e[0]", "e[1]"] and r.input_labels == ["u_plant"]
    assert r.trace_labels == ["member 0", "member 1"] and r.ntraces == 2
    assert np.array_equal(r.outputs[2, 1], tr["e"][:, 1, 0]) and np.array_equal(r.time, tr.t)
    assert np.array_equal(r.states[1, 0], tr["plant.x"][:, 0, 1])
    with pytest.raises(ConfigError, match="outputs"):
        tr.to_timeresponse(outputs=None)


# ============================================================================ data out
def test_to_xarray_dims_values_and_attrs(demo):
    pytest.importorskip("xarray")
    cfg, res, _ = demo
    tr = res.trajectory
    tr_cfg = na.Trajectory(tr.t, tr.signals, dict(tr.meta, config=cfg, units={"plant.x": "rad, rad/s"}))
    ds = tr_cfg.to_xarray()
    assert set(ds.data_vars) == set(tr.signals)
    assert ds["plant.x"].dims == ("time", "member", "plant.x.component")
    assert ds["ctrl.Theta.norm"].dims == ("time", "member")
    assert ds.sizes["time"] == 51 and ds.sizes["member"] == 2
    assert np.array_equal(ds["e"].sel(member=1).values, tr["e"][:, 1, :])
    assert np.array_equal(ds["time"].values, tr.t) and ds["time"].attrs["units"] == "s"
    assert ds["plant.x"].attrs["units"] == "rad, rad/s" and "units" not in ds["e"].attrs
    assert json.loads(ds.attrs["config"])["plant"]["type"] == "wing_rock"
    assert ds.attrs["dt"] == 1e-3 and ds.attrs["engine"] == "eager"
    assert list(tr.to_xarray(signals=["u"]).data_vars) == ["u"]


def test_metrics_frame_has_one_row_per_member_and_parameter_columns(demo):
    pytest.importorskip("pandas")
    _, res, metrics = demo
    f = res.metrics_frame(metrics, params={"nu": [0.0, 0.02], "Gamma": 1e4})
    assert list(f.index) == [0, 1] and f.index.name == "member"
    assert list(f.columns[:2]) == ["nu", "Gamma"]
    assert f["nu"].tolist() == [0.0, 0.02] and f["Gamma"].tolist() == [1e4, 1e4]
    for k in ("rms_error", "max_control", "diverged"):
        assert f[k].tolist() == metrics[k]
    # the per-member values `neuroadapt run` records in its metrics (member_params) become columns
    carried = res.metrics_frame(dict(metrics, member_params={"law.terms[1].nu": [0.0, 0.02]}))
    assert carried["law.terms[1].nu"].tolist() == [0.0, 0.02]
    assert res.metrics_frame()["rms_error"].tolist() == pytest.approx(res.metrics()["rms_error"])
    with pytest.raises(ConfigError, match="params.nu"):
        res.metrics_frame(metrics, params={"nu": [1.0, 2.0, 3.0]})


def test_missing_optional_dependency_names_the_extra():
    with pytest.raises(MissingDependency, match=r'neuroadapt\[data\]'):
        require("neuroadapt_no_such_module", "data", "Trajectory.to_xarray")


# ============================================================================ displays
def test_reprs_are_short_and_say_shapes_engine_and_timing(demo):
    _, res, _ = demo
    text = repr(res)
    assert len(text) < 800 and len(text.splitlines()) <= 8, text
    assert "B = 2" in text and "50 steps of 1 ms (rk4)" in text and "engine eager" in text and "steps/s" in text
    assert "0 of 2" in text and "51 samples" in text
    assert "<table>" in res._repr_html_() and "<table>" in res.trajectory._repr_html_()
    assert repr(res.trajectory).startswith("Trajectory: 51 samples") and "plant.x (2,)" in repr(res.trajectory)


def test_loop_and_block_reprs_name_slots_states_and_buffers():
    plant = na.LinearPlant(A2, B2, C2, x0=[1.0, 0.0])
    loop = ClosedLoop(plant, ConstantInput(0.0))
    text = repr(loop)
    assert text.splitlines()[0] == "ClosedLoop: 2 blocks"
    assert "plant LinearPlant, ctrl ConstantInput" in text and "2 entries: plant.x (2,)" in text
    b = repr(plant)
    assert b.splitlines()[0] == "LinearPlant (slot 'plant')"
    assert "x (2,) continuous" in b and "A (2, 2)" in b and "D (1, 1)" in b
    assert "<table>" in plant._repr_html_() and "<table>" in loop._repr_html_()
    # a controller whose state shape comes from the loop still has a repr before it is in one
    mrac = na.MRAC(na.GaussianRBF.grid([-1.0, -1.0], [1.0, 1.0], 3, 0.8, True), na.AdaptiveLaw(10.0, [na.Gradient()]))
    assert "known once the block is in a loop" in repr(mrac) and "network GaussianRBF" in repr(mrac)


# ============================================================================ gymnasium
def _gym_parts(x0=(0.5, 0.0)):
    plant = na.LinearPlant(A2, B2, x0=list(x0))
    return plant, na.ReferenceModel.second_order(2.0, 0.7), na.Step(1.0)


def test_single_env_passes_gymnasium_env_checker():
    pytest.importorskip("gymnasium")
    import warnings

    from gymnasium.utils.env_checker import check_env

    from neuroadapt.interop.gym import TrackingEnv

    env = TrackingEnv(*_gym_parts(), dt=0.02, max_steps=50, R=0.1, u_low=-5.0, u_high=5.0, x0_spread=0.2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    # what is left are gymnasium's advice on a normalised action box and a finite observation box: u is the
    # plant's own input and the state is unbounded, both by design
    advice = ("symmetric and normalized space", "maximum value is infinity", "minimum value is -infinity")
    others = [str(w.message) for w in caught if not any(a in str(w.message) for a in advice)]
    assert not others


def test_env_step_matches_the_exact_solution_and_the_reward_formula():
    pytest.importorskip("gymnasium")
    from neuroadapt.interop.gym import TrackingEnv

    Q, R, dt, u, sub = np.diag([2.0, 0.5]), 0.3, 0.05, 0.8, 5
    env = TrackingEnv(*_gym_parts(x0=(0.4, -0.2)), dt=dt, substeps=sub, Q=Q, R=R)
    obs0, _ = env.reset(seed=0)
    assert np.allclose(obs0, [0.4, -0.2, 0.0, 0.0, 1.0])
    obs1, rew, term, trunc, _ = env.step(np.array([u]))
    # plant: x(dt) = expm(M dt) [x0; u] with M = [[A, B], [0, 0]]; reference model the same with r = 1.
    # On a linear system with a held input, an RK4 step of h is the degree-4 Taylor polynomial of expm(M h).
    def M(A, Bm):
        return np.block([[A, Bm], [np.zeros((1, 3))]])

    def rk4(Mx, h):
        Z = Mx * h
        return np.linalg.matrix_power(np.eye(3) + Z + Z @ Z / 2 + Z @ Z @ Z / 6 + Z @ Z @ Z @ Z / 24, sub)

    Mp, Mm = M(A2, B2), M(np.array([[0.0, 1.0], [-4.0, -2.8]]), np.array([[0.0], [4.0]]))
    z, zm = np.array([0.4, -0.2, u]), np.array([0.0, 0.0, 1.0])
    assert np.abs(obs1[:2] - (rk4(Mp, dt / sub) @ z)[:2]).max() < 1e-14
    assert np.abs(obs1[2:4] - (rk4(Mm, dt / sub) @ zm)[:2]).max() < 1e-14
    assert np.abs(obs1[:2] - (scipy.linalg.expm(Mp * dt) @ z)[:2]).max() < 1e-10
    assert np.abs(obs1[2:4] - (scipy.linalg.expm(Mm * dt) @ zm)[:2]).max() < 1e-9  # RK4 error (2.5e-10 here)
    e0 = np.array([0.4, -0.2])
    assert rew == pytest.approx(-(e0 @ Q @ e0) - R * u * u, rel=1e-14)
    assert not term and not trunc


def test_vector_env_members_equal_single_envs_and_autoreset_on_the_next_step():
    pytest.importorskip("gymnasium")
    from neuroadapt.interop.gym import TrackingEnv, TrackingVectorEnv

    parts = _gym_parts()
    kw = dict(dt=0.02, max_steps=4, R=0.1, x0_spread=0.3)
    venv = TrackingVectorEnv(*parts, num_envs=3, **kw)
    assert venv.observation_space.shape == (3, 5) and venv.action_space.shape == (3, 1)
    assert venv.single_observation_space.shape == (5,)
    obs, info = venv.reset(seed=7)
    assert obs.shape == (3, 5) and obs.dtype == np.float64 and obs in venv.observation_space
    singles = [TrackingEnv(*parts, **kw) for _ in range(3)]
    sobs = [s.reset(seed=7 + i)[0] for i, s in enumerate(singles)]
    assert np.array_equal(obs, np.stack(sobs))
    rng = np.random.default_rng(1)
    for k in range(4):
        a = rng.normal(size=(3, 1))
        obs, rew, term, trunc, _ = venv.step(a)
        for i, s in enumerate(singles):
            o, r, te, tr, _ = s.step(a[i])
            assert np.array_equal(obs[i], o) and rew[i] == r and term[i] == te and trunc[i] == tr
        assert rew.shape == (3,) and term.dtype == bool and trunc.dtype == bool
    assert trunc.all() and not term.any()  # max_steps = 4
    obs, rew, term, trunc, _ = venv.step(np.zeros((3, 1)))  # next-step autoreset
    assert np.all(rew == 0.0) and not term.any() and not trunc.any()
    assert np.allclose(obs[:, 2:], [[0.0, 0.0, 1.0]] * 3)  # x_m(0) = 0, r(0) = 1
    before = obs.copy()
    obs, _ = venv.reset(options={"reset_mask": np.array([False, True, False])})
    assert np.array_equal(obs[[0, 2]], before[[0, 2]]) and obs[1, 0] != before[1, 0]


def test_vector_env_terminates_a_diverging_member_only():
    pytest.importorskip("gymnasium")
    from neuroadapt.interop.gym import TrackingVectorEnv

    plant = na.LinearPlant([[1.0]], [[1.0]], x0=[[0.1], [5.0]])  # unstable: x(t) = x0 e^t
    venv = TrackingVectorEnv(plant, na.ReferenceModel.first_order(-1.0, 1.0), num_envs=2, dt=0.1, bound=5.3)
    venv.reset(seed=0)
    _, _, term, _, _ = venv.step(np.zeros((2, 1)))
    assert term.tolist() == [False, True]


def test_gym_env_rejects_bad_input():
    pytest.importorskip("gymnasium")
    from neuroadapt.interop.gym import TrackingVectorEnv

    plant, ref, r = _gym_parts()
    with pytest.raises(ConfigError, match="ref_model"):
        TrackingVectorEnv(plant, na.ReferenceModel.first_order(), r)
    with pytest.raises(ConfigError, match="num_envs"):
        TrackingVectorEnv(plant, ref, r, num_envs=0)
    with pytest.raises(ConfigError, match="reference: per-member"):
        TrackingVectorEnv(plant, ref, na.Step([[1.0], [2.0]]), num_envs=2)
    with pytest.raises(ConfigError, match="per-member"):
        TrackingVectorEnv(na.WingRock(W_true=np.zeros((2, 6, 1))), ref, r, num_envs=2)


def test_hdf5_without_h5py_names_the_extra(monkeypatch, tmp_path):
    import importlib

    real = importlib.import_module

    def no_h5py(name, *a, **k):
        if name == "h5py":
            raise ImportError("No module named 'h5py'")
        return real(name, *a, **k)

    monkeypatch.setattr(importlib, "import_module", no_h5py)
    with pytest.raises(MissingDependency, match=r'neuroadapt\[hdf5\]'):
        na.Trajectory.open(str(tmp_path / "run.h5"))
    loop = ClosedLoop(na.LinearPlant([[-1.0]], [[1.0]], x0=[1.0]), ConstantInput(0.0))
    with pytest.raises(MissingDependency, match=r'neuroadapt\[hdf5\]'):
        loop.simulate(0.01, 1e-3, compile=False, stream_to=str(tmp_path / "run.h5"))
    assert list(tmp_path.iterdir()) == []  # nothing half-written left behind
