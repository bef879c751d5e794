"""The stepping engines: compiled == eager, fallback, streaming, delay/ZOH, and the benchmark's schema.

Compilation is slow (tens of seconds to minutes for the first build of a shape; the package is
then cached on disk, see :func:`neuroadapt.sim.engine.compile_cache_info`), so every compiled
test shares one small case — wing rock, 3 x 3 RBF + bias, B = 3 with per-member initial states,
gains and delays, a control period of 2 dt and one member that crosses the divergence bound —
compiled once per test session.
"""
import json
import time
import warnings

import numpy as np
import pytest
import torch

import neuroadapt as na
from neuroadapt.sim import ClosedLoop, engine, runners

NO_COMPILER = engine.compile_available(torch.device("cpu"))
needs_compiler = pytest.mark.skipif(NO_COMPILER is not None,
                                    reason=f"compiled engine unavailable here: {NO_COMPILER}")

X0 = [[1.0, 0.0], [-0.5, 0.3], [1.25, 1.0]]  # member 2 passes |x1| = 1.3 within ~0.05 s
GAMMAS = [5.0, 10.0, 20.0]
DELAYS = [0.0, 0.002, 0.005]
RUN = dict(T=0.3, dt=1e-3, batch=3, control_period=0.002, delay=DELAYS, bound=1.3, record_every=7,
           chunk_steps=50)


def small_loop(controller_cls=None):
    net = na.GaussianRBF.grid([-2, -2], [2, 2], 3, width=0.8)
    law = na.AdaptiveLaw(GAMMAS, [na.Gradient(), na.SigmaModification(0.01)])
    ctrl = (controller_cls or na.MRAC)(net, law)
    return ClosedLoop(na.WingRock(x0=torch.tensor(X0, dtype=torch.float64)), ctrl,
                      reference=na.SumOfSines([1.0, 0.5], [0.5, 1.3]),
                      ref_model=na.ReferenceModel.second_order(1.0, 0.707))


def assert_same_run(a, b, tol=1e-9):
    assert sorted(a.final_state) == sorted(b.final_state)
    for k in a.final_state:
        np.testing.assert_allclose(a.final_state[k].numpy(), b.final_state[k].numpy(), rtol=tol, atol=tol,
                                   err_msg=k)
    np.testing.assert_array_equal(a.trajectory.t, b.trajectory.t)
    assert sorted(a.trajectory.signals) == sorted(b.trajectory.signals)
    for k in a.trajectory.signals:
        np.testing.assert_allclose(a.trajectory[k], b.trajectory[k], rtol=tol, atol=tol, err_msg=k)
    for k in a.accum:
        np.testing.assert_allclose(a.accum[k], b.accum[k], rtol=tol, atol=tol, err_msg=k)
    assert a.diverged.tolist() == b.diverged.tolist()
    np.testing.assert_array_equal(a.diverged_time, b.diverged_time)
    assert a.diverged_reason == b.diverged_reason


@pytest.fixture(scope="module")
def eager_run():
    return small_loop().simulate(**RUN, compile=False)


@pytest.fixture(scope="module")
def compiled_run():
    if NO_COMPILER is not None:
        pytest.skip(f"compiled engine unavailable here: {NO_COMPILER}")
    res = small_loop().simulate(**RUN, compile=True)
    assert res.info["engine"] == "compiled", res.info.get("fallback")
    return res


def test_eager_case_exercises_delay_zoh_and_divergence(eager_run):
    assert eager_run.info["engine"] == "eager"
    assert eager_run.diverged.tolist() == [False, False, True]
    assert eager_run.diverged_reason[2] == "plant state exceeded bound"
    assert eager_run.trajectory.meta["delay_steps"] == [0, 2, 5]


@pytest.mark.slow
@needs_compiler
def test_compiled_matches_eager_with_delay_zoh_and_divergence(compiled_run, eager_run):
    assert compiled_run.info["compile_s"] > 0
    assert compiled_run.info["steps_per_s"] > 0
    assert_same_run(compiled_run, eager_run)
    # record instants every 7 steps, calls of at most 50 steps that do not start on an instant: each
    # call fills several record slots, and no sample is lost or shifted (the trajectories agree above)
    n_samples = len(compiled_run.trajectory.t)
    assert compiled_run.info["record_slots"] > 1
    assert compiled_run.info["runner_calls"] < n_samples - 1, compiled_run.info


@pytest.mark.slow
@needs_compiler
def test_auto_with_a_built_package_compiles_from_the_first_step_without_a_trace(compiled_run, monkeypatch):
    """The fingerprint index gives the package's key without a trace: ``compile="auto"`` switches at
    step 0 and gives the compiled engine's bits (a batch the C kernel does not serve: its own test is in
    ``test_ckernel.py``)."""
    monkeypatch.setenv("NEUROADAPT_COMPILE_MIN_S", "0")
    monkeypatch.setattr(runners, "CKERNEL_MAX_MEMBERS", 0)
    # the fingerprint covers every loaded neuroadapt module: index the package with this process's modules
    # (tests run before this one may have loaded more since the fixture compiled)
    small_loop().simulate(**RUN, compile=True)
    res = small_loop().simulate(**RUN, compile="auto")
    a = res.info["auto"]
    assert res.info["engine"] == "compiled" and a["switched_at_step"] == 0, str(a)
    assert "fingerprint index" in a["decision"], a
    assert_same_run(res, compiled_run, tol=0.0)
    # another gain: another fingerprint, so the first steps are eager as usual
    other = varied_loop(gammas=[7.0, 3.0, 40.0]).simulate(**dict(RUN, T=0.05), compile="auto")
    assert other.info["auto"]["switched_at_step"] != 0


@pytest.mark.slow
@needs_compiler
def test_compiled_is_reused_in_process_and_streams_to_npz(compiled_run, tmp_path):
    path = tmp_path / "run.npz"
    res = small_loop().simulate(**RUN, compile=True, stream_to=str(path), stream_chunk=4)
    assert res.info["engine"] == "compiled"
    assert res.info["compile_cache"] == "memory"  # same graph and shapes: no recompilation
    assert path.exists()
    loaded = na.Trajectory.open(str(path)) if hasattr(na, "Trajectory") else res.trajectory
    for traj in (res.trajectory, loaded):
        np.testing.assert_array_equal(traj.t, compiled_run.trajectory.t)
        for k in compiled_run.trajectory.signals:
            np.testing.assert_array_equal(traj[k], compiled_run.trajectory[k], err_msg=k)


def test_streaming_npz_equals_in_memory_eager(eager_run, tmp_path):
    path = tmp_path / "eager.npz"
    res = small_loop().simulate(**RUN, compile=False, stream_to=str(path), stream_chunk=3)
    np.testing.assert_array_equal(res.trajectory.t, eager_run.trajectory.t)
    for k in eager_run.trajectory.signals:
        np.testing.assert_array_equal(res.trajectory[k], eager_run.trajectory[k], err_msg=k)


def varied_loop(gammas=GAMMAS, sigma=0.01, x0=X0, amplitudes=(1.0, 0.5), omegas=(0.5, 1.3), omega_n=1.0):
    """:func:`small_loop` with its numbers changed."""
    net = na.GaussianRBF.grid([-2, -2], [2, 2], 3, width=0.8)
    law = na.AdaptiveLaw(list(gammas), [na.Gradient(), na.SigmaModification(sigma)])
    return ClosedLoop(na.WingRock(x0=torch.tensor(x0, dtype=torch.float64)), na.MRAC(net, law),
                      reference=na.SumOfSines(list(amplitudes), list(omegas)),
                      ref_model=na.ReferenceModel.second_order(omega_n, 0.707))


@pytest.mark.slow
@needs_compiler
@pytest.mark.parametrize("change", [
    dict(loop=dict(gammas=[7.0, 3.0, 40.0])), dict(loop=dict(sigma=0.2)),
    dict(loop=dict(x0=[[0.2, 0.1], [-1.0, 0.0], [1.25, 1.0]])), dict(loop=dict(amplitudes=(2.0, 0.1))),
    dict(loop=dict(omegas=(0.9, 2.0))), dict(loop=dict(omega_n=1.7)),
    dict(run=dict(T=0.5)), dict(run=dict(delay=[0.005, 0.0, 0.002]))])
def test_changed_numbers_reuse_the_compiled_package(compiled_run, change):
    """Gains, sigma, initial states, command amplitudes and frequencies, the reference model, the horizon
    and the delays are inputs of the compiled step: changing them reuses the package (no recompilation).
    The longest delay sets the ring buffer's length, a shape: delays with the same longest one share it."""
    run = dict(RUN, **change.get("run", {}))
    res = varied_loop(**change.get("loop", {})).simulate(**run, compile=True)
    assert res.info["engine"] == "compiled", res.info.get("fallback")
    assert res.info["compile_cache"] == "memory", res.info  # found in this process: nothing compiled
    ref = varied_loop(**change.get("loop", {})).simulate(**run, compile=False)
    assert_same_run(res, ref)


class BranchyMRAC(na.MRAC):
    """An MRAC whose output takes a Python branch on a tensor value (cannot be traced)."""

    def output(self, t, s, sig):
        out = super().output(t, s, sig)
        if bool((sig["x"][:, 0] > 10.0).any()):  # value-dependent control flow
            out["u"] = out["u"] * 0.5
        return out


@pytest.mark.slow
def test_value_dependent_branch_falls_back_to_eager_with_one_warning(monkeypatch, eager_run):
    monkeypatch.setattr(engine.program, "_WARNED", set())
    run = dict(RUN, T=0.05)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = small_loop(BranchyMRAC).simulate(**run, compile=True)
    runtime = [w for w in caught if issubclass(w.category, RuntimeWarning) and "neuroadapt" in str(w.message)]
    assert len(runtime) == 1, [str(w.message) for w in caught]
    assert "eager" in str(runtime[0].message)
    assert res.info["engine"] == "eager"
    # the warning names the block, the method and the line the trace could not take
    assert "in BranchyMRAC.output" in res.info["fallback"] and "test_engine.py" in res.info["fallback"]
    assert "bool((sig" in str(runtime[0].message)
    ref = small_loop(BranchyMRAC).simulate(**run, compile=False)
    assert_same_run(res, ref, tol=0.0)


@pytest.mark.slow
@needs_compiler
def test_kalman_loop_auto_switches_after_a_background_compile_and_all_engines_agree(monkeypatch, tmp_path):
    """The continuous–discrete Kalman filter (noisy measurements, sampled, B = 2) compiles; ``compile="auto"``
    on a batch larger than the C kernel's own starts eager, runs the C kernel while the package compiles
    in another process and switches; eager = auto = compiled = C kernel to 1e-12.

    The background compile is made to finish before the loop looks for it (its ``poll`` waits), so the
    switch happens at a known point whatever the machine's speed."""
    from neuroadapt.observers.kalman import DiscreteKalman
    from neuroadapt.sim.engine import compiled as compiled_mod

    monkeypatch.setenv("NEUROADAPT_CACHE_DIR", str(tmp_path / "cache"))  # a cold cache: the package is built
    monkeypatch.setenv("NEUROADAPT_COMPILE_MIN_S", "0")
    polls = []
    orig_poll = compiled_mod.BackgroundCompile.poll

    def waiting_poll(self):
        polls.append(1)
        while orig_poll(self) is None:
            time.sleep(0.5)
        return orig_poll(self)

    monkeypatch.setattr(compiled_mod.BackgroundCompile, "poll", waiting_poll)
    # two members: a batch the C kernel serves only until the package is built
    monkeypatch.setattr(runners, "CKERNEL_MAX_MEMBERS", 1)
    monkeypatch.setenv("NEUROADAPT_CKERNEL_MIN_S", "0")

    def run(compile):
        plant = na.LinearPlant([[0.0, 1.0], [-2.0, -0.3]], [[0.0], [1.0]], C=[[1.0, 0.0]],
                               x0=[[1.0, 0.0], [0.5, -0.5]])
        obs = DiscreteKalman(0.05, Qc=0.01, R=1e-3, P0=0.5, noise=1e-3, seed=3)
        loop = ClosedLoop(plant, na.LQRController(K=[[1.0, 0.8]]), observer=obs)
        return loop.simulate(3.0, 0.01, batch=2, control_period=0.05, record_every=5, compile=compile)

    eager = run(False)
    auto = run("auto")
    assert polls, "the background compile was never looked for"
    assert auto.info["engine"] == "compiled", auto.info
    a = auto.info["auto"]
    assert a["compile_cache"] is None and a["background_compile_s"] > 0
    assert a["switched_at_step"] is not None and 0 < a["switched_at_step"] < 300, a  # after the probe, before the end
    assert a["ckernel_at_step"] is not None and a["ckernel_at_step"] <= a["switched_at_step"], a  # C kernel meanwhile
    comp = run(True)  # the package the background process built, from the in-process table
    assert comp.info["engine"] == "compiled" and comp.info["compile_cache"] in ("memory", "disk")
    ck = run("c")
    assert ck.info["engine"] == "ckernel" and ck.info["compile_cache"] in ("memory", "disk"), ck.info
    for res in (auto, comp, ck):
        for k in ("obs.xhat", "obs.P", "obs.z", "plant.x", "u"):
            np.testing.assert_allclose(res.trajectory[k], eager.trajectory[k], rtol=0, atol=1e-12, err_msg=k)
        for k, v in eager.accum.items():
            np.testing.assert_allclose(res.accum[k], v, rtol=1e-12, atol=1e-12, err_msg=k)


@pytest.mark.slow
@needs_compiler
def test_a_compile_the_run_did_not_wait_for_serves_the_next_run(tmp_path, monkeypatch):
    """The default: a run that ends before its background compile leaves the compile to finish, so the
    next run of the same loop runs compiled from its first step, with the eager engine's numbers."""
    from neuroadapt.sim.engine import compiled as compiled_mod

    monkeypatch.setenv("NEUROADAPT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(compiled_mod, "_COMPILED", {})  # nor the packages this process already holds
    monkeypatch.setenv("NEUROADAPT_COMPILE_MIN_S", "0")
    monkeypatch.setenv("NEUROADAPT_COMPILE_DETACH", "1")
    monkeypatch.setattr(runners, "CKERNEL_MAX_MEMBERS", 0)  # the package path, not the C kernel's
    monkeypatch.setenv("NEUROADAPT_CKERNEL_MIN_S", "1e12")  # eager while it compiles, not the C kernel
    first = varied_loop(gammas=[7.0, 3.0, 40.0]).simulate(**RUN, compile="auto")
    assert first.info["engine"] == "eager" and "left to finish" in first.info["auto"]["decision"], first.info
    locks = lambda: list((tmp_path / "cache").rglob("*.lock"))  # noqa: E731
    assert locks(), "no compile was left running"
    deadline = time.time() + 900
    while locks() and time.time() < deadline:  # the detached compile removes its lock when it is done
        time.sleep(1.0)
    assert not locks() and list((tmp_path / "cache").rglob("chunk-*.pt2")), "the detached compile wrote no package"
    second = varied_loop(gammas=[7.0, 3.0, 40.0]).simulate(**RUN, compile="auto")
    a = second.info["auto"]
    assert second.info["engine"] == "compiled" and a["switched_at_step"] == 0, a
    eager = varied_loop(gammas=[7.0, 3.0, 40.0]).simulate(**RUN, compile=False)
    assert_same_run(second, eager)


def test_auto_stays_eager_for_a_short_run_and_says_why(monkeypatch):
    """A run whose eager steps left take less than the thresholds stays eager, bit for bit."""
    monkeypatch.setenv("NEUROADAPT_COMPILE_MIN_S", "1e9")
    monkeypatch.setenv("NEUROADAPT_CKERNEL_MIN_S", "1e9")
    auto = shared_gain_loop().simulate(0.3, 1e-3, batch=2, compile="auto")
    eager = shared_gain_loop().simulate(0.3, 1e-3, batch=2, compile=False)
    assert auto.info["engine"] == "eager" and auto.info["auto"]["decision"].startswith("eager: short run")
    assert auto.info["auto"]["eager_step_s"] > 0
    for k in eager.trajectory.signals:
        np.testing.assert_array_equal(auto.trajectory[k], eager.trajectory[k], err_msg=k)


def test_packer_round_trip():
    d = {"a": torch.arange(6, dtype=torch.float64).reshape(2, 3), "b": torch.tensor([True, False]),
         "c": torch.ones(4, 1, dtype=torch.float64), "d": torch.tensor([3, -1])}
    p = engine.Packer(d)
    pools = p.pack(d)
    assert len(pools) == 3  # float64, bool, int64
    back = p.unpack(pools)
    fast = p.views(pools)
    for k, v in d.items():
        assert back[k].dtype == v.dtype and torch.equal(back[k], v)
        assert fast[k].shape == v.shape and torch.equal(fast[k], v)
        assert fast[k].untyped_storage().data_ptr() == pools[p.dtypes.index(v.dtype)].untyped_storage().data_ptr()


def test_pool_carry_is_reused_only_unchanged():
    d = {"y": torch.zeros(2, 3, dtype=torch.float64), "alive": torch.ones(2, dtype=torch.bool)}
    p = engine.Packer(d)
    pools = p.pack(d)
    owner = object()
    c = engine.PoolCarry(p.views(pools), pools, owner)
    assert c.pools_for(owner) is c.pools and c.pools_for(object()) is None
    c["y"][0, 0] = 5.0  # in place: lands in the pool, still reusable
    assert c.pools_for(owner) is not None and pools[0][0] == 5.0
    c["y"] = torch.ones(2, 3, dtype=torch.float64)  # replaced: must be packed again
    assert c.pools_for(owner) is None


@pytest.mark.slow
def test_bench_quick_json_schema_and_agreement(capsys):
    from neuroadapt.cli import main

    # T = 0.6 s: the eager variant runs its own 0.5 s and is checked against the numpy loop's 0.5 s
    rc = main(["bench", "--quick", "--json", "--T", "0.6"])
    assert rc == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    doc = json.loads(last)
    assert set(doc) >= {"variants", "ratios", "machine"}
    names = {"neuroadapt_b1", "neuroadapt_b1024", "numpy_loop_b1", "numpy_vectorized_b1024",
             "scipy_solve_ivp_b1", "python_control_b1"}
    assert set(doc["variants"]) >= names
    for name, v in doc["variants"].items():
        if v.get("note", "").startswith("not run") and name == "python_control_b1":
            continue  # python-control not installed
        assert {"run_steps_per_s", "rms_error", "batch"} <= set(v), name
        assert v["agrees"], (name, v)
        assert v["run_steps_per_s"] > 0
    assert doc["machine"]["torch_threads"] >= 1
    for k in ("b1024_vs_numpy_vectorized", "b1024_vs_solve_ivp", "b1_vs_solve_ivp"):
        assert k in doc["ratios"]
    assert doc["variants"]["eager_b1"]["sim_time_s"] == pytest.approx(0.5)
    assert doc["ratios"]["eager_b1_vs_numpy_loop"] > 0


def test_bench_case_file_writes_the_engine_choice_as_a_yaml_value(tmp_path):
    """``--ttr-compile false`` and the ``--auto`` section's eager runs: the config says ``compile: false``
    (a boolean the config accepts), and the horizon is the requested number of steps."""
    from neuroadapt.bench import CASE, _case_file
    from neuroadapt.config import load as load_config

    for given, want in (("false", False), ("true", True), ("auto", "auto")):
        cfg = load_config(_case_file(str(tmp_path), given, T=2000 * CASE["sim"]["dt"], name=given))
        assert cfg["sim"]["compile"] == want
        assert round(cfg["sim"]["T"] / cfg["sim"]["dt"]) == 2000


def test_bench_compile_check_reports_the_engine_and_the_fallback_reason(monkeypatch):
    """A config that cannot run compiled (here: compilation disabled) is a row with engine "eager" and
    the reason, not a failure of the check."""
    import os

    from neuroadapt.bench import compiles_bench

    monkeypatch.setenv("NEUROADAPT_COMPILE", "0")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    doc = compiles_bench([os.path.join(root, "configs", "wingrock_sigma.yaml")], steps=5, log=lambda m: None)
    row = doc["configs"]["wingrock_sigma"]
    assert (doc["compiled"], doc["total"]) == (0, 1)
    assert row["engine"] == "eager" and "NEUROADAPT_COMPILE" in row["fallback"], row


@pytest.mark.slow
def test_bench_auto_section_times_both_engines_in_fresh_processes(monkeypatch):
    """A run too short to compile: both rows run eagerly, and the auto row says why."""
    from neuroadapt.bench import auto_bench

    monkeypatch.setenv("NEUROADAPT_CKERNEL_MIN_S", "1e9")  # the processes' thresholds: the run is short

    doc = auto_bench(steps=(300,), log=lambda m: None)  # past the 200 timed steps, far below 20 s
    (row,) = doc["rows"]
    assert row["steps"] == 300 and row["eager_s"] > 0 and row["auto_s"] > 0, row
    assert row["auto_engine"] == "eager" and row["auto_decision"].startswith("eager: short run"), row
    assert row["auto_vs_eager"] == pytest.approx(row["auto_s"] / row["eager_s"])


# ---------------------------------------------------------------------------- member blocks
BLOCK_X0 = [[1.0, 0.0], [-0.5, 0.3], [1.25, 1.0], [0.2, -0.4], [0.8, 0.1],
            [-1.0, 0.5], [0.0, 0.0], [0.6, -0.2], [-0.3, -0.6], [1.1, 0.2]]  # member 2 diverges
BLOCK_DELAYS = [0.0, 0.002, 0.005, 0.001, 0.0, 0.003, 0.004, 0.0, 0.002, 0.001]
BLOCK_RUN = dict(T=0.3, dt=1e-3, batch=10, control_period=0.002, delay=BLOCK_DELAYS, bound=1.3, record_every=7,
                 chunk_steps=50, state0={"plant.x": BLOCK_X0})


def shared_gain_loop():
    """The small case with gains shared by the members (batch-generic: it runs on member blocks)."""
    net = na.GaussianRBF.grid([-2, -2], [2, 2], 3, width=0.8)
    law = na.AdaptiveLaw(10.0, [na.Gradient(), na.SigmaModification(0.01)])
    return ClosedLoop(na.WingRock(), na.MRAC(net, law), reference=na.SumOfSines([1.0, 0.5], [0.5, 1.3]),
                      ref_model=na.ReferenceModel.second_order(1.0, 0.707))


def test_plan_blocks():
    assert engine.plan_blocks(1, 2) == 1
    assert engine.plan_blocks(1024, 2) == 4          # 256 per block, a multiple of the threads
    assert engine.plan_blocks(1024, 1) == 4
    assert engine.plan_blocks(64, 2) == 2            # split only to occupy both threads
    assert engine.plan_blocks(20, 2) == 1            # fewer than MIN_BLOCK per thread
    assert engine.plan_blocks(10, 2, block_size=4) == 4   # ceil(10/4) = 3, rounded up to a multiple of 2
    assert engine.plan_blocks(10, 1, block_size=4) == 3
    assert engine.plan_blocks(1024, 2, block_size=0) == 1


def test_block_split_join_round_trip_with_padding():
    prog, carry = _program(shared_gain_loop(), batch=10)
    r = engine.BlockedChunk(prog, carry, n_blocks=4, threads=1)
    assert (r.b, r.pad) == (3, 2)
    parts = r.split(carry)
    assert len(parts) == 4 and all(p["y"].shape[0] == 3 for p in parts) and parts[0]["buf"].shape[1] == 3
    back = engine.BlockCarry(parts, r)  # what a blocked run hands back: entries joined when read
    for k, v in carry.items():
        assert torch.equal(back[k], v), k
    assert torch.equal(parts[3]["y"][1:], carry["y"][:1].expand(2, -1))  # padding = copies of member 0


def test_per_member_parameters_run_as_one_kernel():
    """A per-member gain is a (B,) tensor the step reads: no member blocks, the reason is recorded."""
    net = na.GaussianRBF.grid([-2, -2], [2, 2], 3, width=0.8)
    law = na.AdaptiveLaw(torch.linspace(5.0, 20.0, 40), [na.Gradient(), na.SigmaModification(0.01)])
    loop = ClosedLoop(na.WingRock(), na.MRAC(net, law), reference=na.SumOfSines([1.0], [0.5]),
                      ref_model=na.ReferenceModel.second_order(1.0, 0.707))
    prog, carry = _program(loop, batch=40)
    runner, layout = engine.compiled_runner(prog, carry, block_size=8)
    assert isinstance(runner, engine.CompiledChunk)
    assert layout["blocks"] == 1 and "per-member" in layout["blocking"], layout
    prog, carry = _program(shared_gain_loop(), batch=40)
    runner, layout = engine.compiled_runner(prog, carry, block_size=8)
    assert isinstance(runner, engine.BlockedChunk) and layout["blocking"] is None
    assert layout["blocks"] == engine.plan_blocks(40, torch.get_num_threads(), 8) >= 5


def _program(loop, batch):
    """The StepProgram and initial carry of a wing-rock run (what ClosedLoop._run builds), without running."""
    captured = {}
    orig = engine.compiled_runner

    def grab(prog, carry, block_size=None):
        captured["prog"], captured["carry"] = prog, {k: v.clone() for k, v in carry.items()}
        raise _Stop()

    class _Stop(Exception):
        pass

    engine_mod = __import__("neuroadapt.sim.runners", fromlist=["compiled_runner"])
    engine_mod.compiled_runner = grab
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loop.simulate(T=0.01, dt=1e-3, batch=batch, delay=0.002, compile=True)
    finally:
        engine_mod.compiled_runner = orig
    return captured["prog"], captured["carry"]


@pytest.mark.slow
@needs_compiler
def test_member_blocks_on_two_threads_match_eager():
    """Blocks of 3 (+ 2 padding members) on two threads through the C interface == the eager run:
    per-member delays and initial states travel with the members, the diverged member is frozen."""
    eager = shared_gain_loop().simulate(**BLOCK_RUN, compile=False)
    assert eager.diverged.tolist() == [False, False, True] + [False] * 7
    prev = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        res = shared_gain_loop().simulate(**BLOCK_RUN, compile=True, block_size=3)
    finally:
        torch.set_num_threads(prev)
    assert res.info["engine"] == "compiled", res.info.get("fallback")
    assert (res.info["blocks"], res.info["block_size"], res.info["threads"]) == (4, 3, 2), res.info
    assert_same_run(res, eager)


def test_a_package_being_compiled_by_a_live_process_is_waited_for_not_compiled_again(tmp_path):
    """The package's lock file: a second compile of the same package waits for the first's package; a
    lock whose process is gone is taken over."""
    from neuroadapt.sim.engine import compiled as compiled_mod

    path = str(tmp_path / "chunk-abc.pt2")
    lock = path[:-4] + ".lock"
    assert compiled_mod._take_lock(lock)  # this (live) process compiles
    assert not compiled_mod._take_lock(lock)
    waiting = compiled_mod.BackgroundCompile({"path": path})  # no graph needed: it never compiles
    assert not waiting.owner and waiting.proc is None
    assert waiting.poll() is None
    with open(path, "wb") as fh:  # the other process's package lands
        fh.write(b"package")
    assert waiting.poll() is True
    # a lock left by a process that no longer exists is stale
    with open(lock, "w") as fh:
        fh.write("999999999")
    assert compiled_mod._take_lock(lock)
    with open(lock) as fh:
        assert int(fh.read()) == __import__("os").getpid()


@pytest.mark.slow
@needs_compiler
def test_a_batch_that_splits_into_the_same_blocks_reuses_the_package():
    """The block's package is keyed by the block, not the batch: 10 members (4 blocks of 3, 2 padding)
    and then 12 members (4 blocks of 3) compile once; the second run equals its eager run.  (Not 6 or 9:
    a constant whose length is the batch's — here the 9 RBF centres — is taken for a per-member
    parameter, and the batch then runs as one kernel: correct, but not blocked.)"""
    prev = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        first = shared_gain_loop().simulate(**BLOCK_RUN, compile=True, block_size=3)
        twelve = dict(BLOCK_RUN, batch=12, delay=BLOCK_DELAYS + [0.001, 0.0],
                    state0={"plant.x": BLOCK_X0 + [[0.4, 0.4], [-0.7, 0.1]]})
        res = shared_gain_loop().simulate(**twelve, compile=True, block_size=3)
    finally:
        torch.set_num_threads(prev)
    assert first.info["engine"] == res.info["engine"] == "compiled", (first.info, res.info)
    assert (res.info["blocks"], res.info["block_size"]) == (4, 3), res.info
    assert res.info["compile_cache"] == "memory", res.info  # found in this process: nothing compiled
    assert_same_run(res, shared_gain_loop().simulate(**twelve, compile=False))


def test_background_compile_niceness_reads_the_environment(monkeypatch):
    from neuroadapt.sim.engine.compiled import DEFAULT_NICE, compile_niceness
    monkeypatch.delenv("NEUROADAPT_COMPILE_NICE", raising=False)
    assert compile_niceness() == DEFAULT_NICE
    for v, want in (("19", 19), ("0", 0), ("40", 19), ("-3", 0), ("x", DEFAULT_NICE), (" ", DEFAULT_NICE)):
        monkeypatch.setenv("NEUROADAPT_COMPILE_NICE", v)
        assert compile_niceness() == want, v


def test_a_failed_background_compile_is_reported_by_its_error_line_not_its_last_hint():
    from neuroadapt.sim.engine.compiled import error_line
    log = ["Traceback (most recent call last):", '  File "x.py", line 3, in <module>', "    f()",
           "torch._dynamo.exc.Unsupported: data dependent operator: aten._local_scalar_dense.default",
           "", "from user code:", '   File "blocks.py", line 72, in f', "",
           "Use tlparse to see full graph. (https://github.com/pytorch/tlparse?tab=readme-ov-file#tlparse)"]
    assert error_line(log) == "torch._dynamo.exc.Unsupported: data dependent operator: aten._local_scalar_dense.default"
    assert error_line(["RuntimeError: first", "ValueError: second", "a hint"]) == "ValueError: second"
    assert error_line(["killed", ""]) == "killed" and error_line([" ", ""]) is None
