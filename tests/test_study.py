"""Studies: seeds, task expansion, executors (local pool, Dask), retries, resume, the CLI's errors.

Every study here is wing rock with a 3 x 3 RBF grid, T = 0.05 s on the eager engine; the plant is
``tests/_study_plants.py:FaultOnce`` (wing rock that can fail on purpose inside a worker).
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from neuroadapt.cli import main
from neuroadapt.study import Study, StudySpec, expand, load_output, parse_draw
from neuroadapt.study.tasks import run_task

HERE = os.path.dirname(os.path.abspath(__file__))
W_STAR = [0.8, 0.2314, 0.6918, -0.6245, 0.0095, 0.0214]
GRID = ["law.Gamma=[1.0, 100.0]", "law.terms[1]=[{type: sigma, sigma: 0.0}, {type: ocm, nu: 0.02}]"]
DRAWS = ["plant.x0~normal([1.0, 0.0], 0.2)", "plant.W_true~*uniform(0.7, 1.3)"]
MC, SEED = 3, 7


def config(fault="none", marker="", after=0):
    return {
        "name": "study test",
        "plant": {"type": "_study_plants:FaultOnce", "W_true": [[w] for w in W_STAR], "x0": [1.0, 0.0],
                  "fault": fault, "marker": marker, "after": after},
        "network": {"type": "rbf", "low": [-2.0, -2.0], "high": [2.0, 2.0], "n": 3, "width": 1.0, "bias": True},
        "law": {"Gamma": 10.0, "terms": [{"type": "gradient"}, {"type": "sigma", "sigma": 0.01}]},
        "controller": {"type": "mrac"},
        "reference": {"type": "sine", "amplitude": 1.0, "omega": 1.0},
        "ref_model": {"type": "second_order", "omega_n": 1.0, "zeta": 0.707},
        "sim": {"T": 0.05, "dt": 1.0e-3, "compile": False},
    }


def study(out, cfg=None, **kw):
    opts = dict(grid=GRID, mc=MC, draws=DRAWS, seed=SEED, workers=2, figures=False)
    opts.update(kw)
    return Study(cfg or config(), out, **opts)


def results(ds):
    """The dataset without its attributes (which hold the config text)."""
    return ds.drop_attrs()


def assert_same(a, b, tol=1e-12):
    for name in a.data_vars:
        x, y = a[name].values, b[name].values
        if x.dtype == object:
            assert (x == y).all(), name
        else:
            np.testing.assert_allclose(x, y, rtol=0, atol=tol, err_msg=name)
    for name in a.coords:
        assert np.array_equal(a[name].values, b[name].values), name


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A 2 x 2 study on the local backend with 2 workers."""
    return study(tmp_path_factory.mktemp("ref") / "study").run()


# ---------------------------------------------------------------------------- draws and tasks
def test_draws_come_from_seedsequence_spawned_per_grid_point():
    spec = StudySpec.from_options(GRID, MC, DRAWS, SEED)
    base = {"plant": {"x0": [1.0, 0.0], "W_true": [[w] for w in W_STAR]}}
    for k in range(spec.n_tasks):
        rng = np.random.default_rng(np.random.SeedSequence(SEED).spawn(4)[k])
        x0 = rng.normal([1.0, 0.0], 0.2, size=(MC, 2))
        w = rng.uniform(0.7, 1.3, size=(MC, 6, 1)) * np.asarray(W_STAR)[:, None]
        d = spec.member_draws(k, base)
        assert np.array_equal(d["plant.x0"], x0) and np.array_equal(d["plant.W_true"], w)
    assert not np.array_equal(spec.member_draws(0, base)["plant.x0"], spec.member_draws(1, base)["plant.x0"])
    other = StudySpec.from_options(GRID, MC, DRAWS, SEED + 1)
    assert not np.array_equal(spec.member_draws(0, base)["plant.x0"], other.member_draws(0, base)["plant.x0"])


def test_loguniform_draws_stay_in_range_and_spread_over_decades():
    d = parse_draw("law.Gamma~loguniform(1, 1e4)")
    x = d.sample(np.random.default_rng(0), 4000, 10.0)
    assert x.shape == (4000,) and x.min() >= 1 and x.max() <= 1e4
    counts = np.histogram(np.log10(x), bins=4, range=(0, 4))[0]
    assert counts.min() > 0.2 * 4000  # uniform in log10: about 1000 per decade


def test_tasks_are_the_cartesian_product_with_members_as_the_batch():
    tasks = expand(config(), StudySpec.from_options(GRID, MC, DRAWS, SEED))
    assert [t.index for t in tasks] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    t = tasks[3]
    assert t.config["law"]["Gamma"] == 100.0 and t.config["law"]["terms"][1] == {"type": "ocm", "nu": 0.02}
    assert t.config["sim"]["batch"] == MC and np.array_equal(np.asarray(t.config["plant"]["x0"]), t.draws["plant.x0"])


# ---------------------------------------------------------------------------- executors agree
@pytest.mark.slow
def test_study_equals_direct_simulate_of_each_grid_point(reference):
    from neuroadapt.config import build, metrics_kwargs, resolve

    ds = reference.dataset
    assert list(ds["rms_error"].dims) == ["law.Gamma", "law.terms[1]", "member"]
    assert (ds["status"].values == "ok").all()
    for t in expand(config(), StudySpec.from_options(GRID, MC, DRAWS, SEED)):
        cfg = resolve(t.config)
        loop, kw = build(cfg)
        m = loop.simulate(**kw).metrics(**metrics_kwargs(cfg))
        sel = ds.isel({"law.Gamma": t.index[0], "law.terms[1]": t.index[1]})
        for key in ("rms_error", "max_error", "control_rms", "hf_fraction_u", "weight_norm_final"):
            np.testing.assert_allclose(sel[key].values, m[key], rtol=0, atol=1e-12, err_msg=key)
        np.testing.assert_array_equal(sel["plant.x0"].values, t.draws["plant.x0"])
    # the members really differ (draws reached the plant), and Gamma changes the result
    assert np.ptp(ds["rms_error"].values[0, 0]) > 0
    assert not np.allclose(ds["weight_norm_final"].values[0], ds["weight_norm_final"].values[1])


@pytest.mark.slow
def test_one_worker_and_two_workers_give_the_same_dataset(reference, tmp_path):
    one = study(tmp_path / "one", workers=1).run()
    assert_same(results(one.dataset), results(reference.dataset))
    files = sorted(os.listdir(reference.out_dir))
    assert files == [".neuroadapt-run", "config.yaml", "manifest.json", "study.json", "study.nc"] + [
        f"task-000{i}.npz" for i in range(4)]
    man = reference.manifest
    assert man["n_ok"] == 4 and {t["engine"] for t in man["tasks"]} == {"eager"}
    assert all(t["attempts"] == 1 and t["host"] and t["wall_s"] > 0 for t in man["tasks"])


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_dataset(reference, tmp_path):
    pytest.importorskip("distributed")
    out = study(tmp_path / "dask", backend="dask", workers=2).run()
    assert out.manifest["executor"]["backend"] == "dask" and out.manifest["executor"]["workers"] == 2
    assert_same(results(out.dataset), results(reference.dataset))


# ---------------------------------------------------------------------------- failures
@pytest.mark.slow
@pytest.mark.parametrize("fault", ["raise", "exit"])
def test_a_task_that_fails_once_is_retried_with_the_same_result(reference, tmp_path, fault):
    out = study(tmp_path / "s", cfg=config(fault, str(tmp_path / "marker"))).run()
    assert os.path.exists(tmp_path / "marker" / "done")  # the fault happened
    assert out.failed == [] and max(t["attempts"] for t in out.manifest["tasks"]) == 2
    assert_same(results(out.dataset), results(reference.dataset))


@pytest.mark.slow
def test_a_task_that_always_fails_is_recorded_and_the_study_finishes(tmp_path):
    out = Study(config(), tmp_path / "s", grid=["plant.fault=[none, always]"], mc=2, workers=2, figures=False).run()
    bad = [t for t in out.manifest["tasks"] if t["status"] != "ok"]
    assert out.failed == ["task-0001"] and bad[0]["attempts"] == 2 and "always fails" in bad[0]["error"]
    assert list(out.dataset["status"].values) == ["ok", "failed"]
    assert np.isnan(out.dataset["rms_error"].values[1]).all() and np.isfinite(out.dataset["rms_error"].values[0]).all()


@pytest.mark.slow
def test_resume_after_a_kill_skips_finished_tasks_and_equals_an_uninterrupted_study(reference, tmp_path):
    marker = str(tmp_path / "marker")
    cfg = config("kill_parent", marker, after=2)
    path = tmp_path / "cfg.yaml"
    from neuroadapt.config import dump

    dump(cfg, path)
    out = tmp_path / "s"
    argv = ["sweep", str(path), "--out", str(out), "--mc", str(MC), "--seed", str(SEED), "--workers", "1",
            "--no-figures"] + [a for g in GRID for a in ("--grid", g)] + [a for d in DRAWS for a in ("--draw", d)]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([HERE, os.path.dirname(HERE)]))
    proc = subprocess.run([sys.executable, "-m", "neuroadapt.cli"] + argv, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == -9, proc.stderr  # killed by the fault in its third task
    work = tmp_path / ".s.study"
    assert not out.exists() and work.is_dir()
    before = {}
    for f in sorted(work.glob("task-*.json")):
        before[f.stem] = json.loads(f.read_text())
    assert 1 <= len(before) <= 2 and all(r["status"] == "ok" for r in before.values())
    assert main(argv) == 2  # without --resume the interrupted study is not overwritten
    assert main(argv + ["--resume"]) == 0
    done = load_output(out)
    entries = {t["task"]: t for t in done.manifest["tasks"]}
    for name, rec in before.items():  # not run again: same process, same wall time
        assert entries[name]["pid"] == rec["pid"] and entries[name]["wall_s"] == rec["wall_s"]
    assert len({t["pid"] for t in entries.values()}) == 2
    assert not work.exists()
    assert_same(results(done.dataset), results(reference.dataset))


@pytest.mark.slow
def test_plot_command_draws_a_study_and_a_run_directory(reference, tmp_path, capsys):
    from neuroadapt.runner import run_to_dir

    assert main(["plot", reference.out_dir, "--out", str(tmp_path / "figs")]) == 0
    assert sorted(os.listdir(tmp_path / "figs")) == ["bands.png", "heatmap.png", "summary.png"]
    cfg = config()
    cfg["plant"]["type"] = "wing_rock"
    for k in ("fault", "marker", "after"):
        del cfg["plant"][k]
    cfg["plant"]["x0"] = [[1.0, 0.0]] * 12  # 12 members: the run figure draws bands
    run_to_dir(cfg, tmp_path / "run", figures=False)
    assert main(["plot", str(tmp_path / "run")]) == 0
    assert os.path.getsize(tmp_path / "run" / "run.png") > 0
    assert main(["plot", str(tmp_path)]) == 2
    assert "neither a run directory" in capsys.readouterr().err


def test_study_figures_draw_the_median_and_band_of_the_members():
    import xarray as xr

    from neuroadapt.viz.study import plot_heatmap, plot_metric_vs_key

    rng = np.random.default_rng(0)
    rms = rng.lognormal(size=(3, 2, 50))
    ds = xr.Dataset({"rms_error": (("law.Gamma", "law.terms[1]", "member"), rms),
                     "hf_fraction_u": (("law.Gamma", "law.terms[1]", "member"), np.full((3, 2, 50), np.nan))},
                    coords={"law.Gamma": [1.0, 10.0, 100.0], "law.terms[1]": ["a", "b"]})
    fig = plot_metric_vs_key(ds, "rms_error", "law.Gamma", "law.terms[1]")
    ax = fig.axes[0]
    for j, line in enumerate(ax.lines):
        np.testing.assert_allclose(line.get_ydata(), np.median(rms[:, j], axis=1))
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert np.isclose(band.min(), np.percentile(rms[:, 0], 5, axis=1).min())
    assert np.isclose(band.max(), np.percentile(rms[:, 0], 95, axis=1).max())
    heat = plot_heatmap(ds, "rms_error", "law.Gamma", "law.terms[1]")
    np.testing.assert_allclose(heat.axes[0].images[0].get_array(), np.median(rms, axis=2).T)
    plot_metric_vs_key(ds, "hf_fraction_u", "law.Gamma")  # a metric never measured: drawn as a note


# ---------------------------------------------------------------------------- bad specs
@pytest.mark.parametrize("args, field", [
    (["--grid", "law.Gama=[1, 10]"], "--grid law.Gama"),
    (["--grid", "plant.speed=[1, 10]"], "--grid plant.speed"),
    (["--grid", "law.Gamma=[]"], "--grid law.Gamma"),
    (["--grid", "law.Gamma"], "--grid"),
    (["--mc", "4", "--draw", "plant.x0~gauss(0, 1)"], "--draw plant.x0"),
    (["--mc", "4", "--draw", "plant.x0~normal(0, 1"], "--draw"),
    (["--mc", "4", "--draw", "plant.x0~normal(0, -1)"], "--draw plant.x0"),
    (["--mc", "4", "--draw", "ref_model.omega_n~uniform(0.5, 2)"], "--draw ref_model.omega_n"),
    (["--mc", "0"], "--mc"),
    (["--mc", "four"], "--mc"),
    (["--draw", "plant.x0~normal(0, 1)"], "--mc"),
    (["--workers", "0"], "--workers"),
])
def test_bad_sweep_specs_are_one_line_errors_with_exit_2(tmp_path, capsys, args, field):
    from neuroadapt.config import dump

    path = tmp_path / "cfg.yaml"
    dump(config(), path)
    rc = main(["sweep", str(path), "--out", str(tmp_path / "s")] + args)
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"neuroadapt sweep: error: {field}"), err
    assert not (tmp_path / "s").exists() and not (tmp_path / ".s.study").exists()


def test_run_task_is_the_config_run(tmp_path):
    """The worker function adds nothing to a run: a task config run directly gives its metrics."""
    t = expand(config(), StudySpec.from_options(GRID, MC, DRAWS, SEED))[1]
    rec = run_task(t.config, points=10)
    assert len(rec["trajectory"].t) <= 10 and rec["trajectory"].batch == MC
    assert rec["info"]["engine"] == "eager" and len(rec["metrics"]["rms_error"]) == MC


# ---------------------------------------------------------------------------- map_items
@pytest.mark.slow  # worker processes start a fresh interpreter each
def test_map_items_in_worker_processes_equals_the_serial_results():
    """The executors' map of a picklable function over items gives, in the order of the items, exactly what
    calling it in this process gives (a reproduction's experiments run side by side the same as in turn)."""
    import _study_plants
    from neuroadapt.study.executors import map_items

    gammas = [1.0, 30.0, 100.0]
    serial = [_study_plants.simulate_gamma(g) for g in gammas]
    mapped = map_items(_study_plants.simulate_gamma, gammas, workers=2)
    assert [r["rms"] for r in mapped] == [r["rms"] for r in serial]
    assert [r["W"] for r in mapped] == [r["W"] for r in serial]
    assert len({r["rms"][0] for r in serial}) == 3  # the gains give different runs: the order is checked
    assert os.getpid() not in {r["pid"] for r in mapped}
    inline = map_items(_study_plants.simulate_gamma, gammas, workers=1)  # in this process, no pool
    assert [r["rms"] for r in inline] == [r["rms"] for r in serial] and {r["pid"] for r in inline} == {os.getpid()}


@pytest.mark.slow  # worker processes start a fresh interpreter each
def test_map_items_names_the_failed_item_and_one_worker_raises_the_error_itself():
    import _study_plants
    from neuroadapt.errors import ConfigError, NeuroadaptError
    from neuroadapt.study.executors import map_items

    with pytest.raises(NeuroadaptError, match=r"item 1 \(-1.0\) failed in a worker: ConfigError: law.Gamma"):
        map_items(_study_plants.simulate_gamma, [1.0, -1.0], workers=2)
    with pytest.raises(ConfigError, match="law.Gamma"):
        map_items(_study_plants.simulate_gamma, [-1.0], workers=1)
    assert map_items(lambda x: 2 * x, [1, 2, 3], workers=1) == [2, 4, 6]  # in process: need not pickle
    with pytest.raises(ConfigError, match="--workers"):
        map_items(abs, [1], workers=0)


def test_workers_from_env_reads_a_positive_integer(monkeypatch):
    from neuroadapt.errors import ConfigError
    from neuroadapt.study.executors import workers_from_env

    monkeypatch.delenv("NEUROADAPT_TEST_JOBS", raising=False)
    assert workers_from_env("NEUROADAPT_TEST_JOBS", 3) == 3
    monkeypatch.setenv("NEUROADAPT_TEST_JOBS", "2")
    assert workers_from_env("NEUROADAPT_TEST_JOBS", 3) == 2
    for bad in ("two", "0"):
        monkeypatch.setenv("NEUROADAPT_TEST_JOBS", bad)
        with pytest.raises(ConfigError, match=f"NEUROADAPT_TEST_JOBS: must be an integer >= 1, got '{bad}'"):
            workers_from_env("NEUROADAPT_TEST_JOBS", 3)


def test_study_compile_threshold_is_study_wide(monkeypatch):
    """``compile="auto"`` in a study weighs the whole study's eager time: the per-task threshold is the
    single-run one over the number of tasks, and a task's background compile outlives the task."""
    from neuroadapt.sim.runners import auto_min_remaining_s
    from neuroadapt.study.study import study_compile_env

    assert study_compile_env(1) == {}
    env = study_compile_env(16)
    assert float(env["NEUROADAPT_COMPILE_MIN_S"]) == pytest.approx(auto_min_remaining_s() / 16)
    assert env["NEUROADAPT_COMPILE_DETACH"] == "1"
    # the C kernel's library is shared, each task's trace is not: divided, but never below the trace,
    # and never above the single-run threshold
    from neuroadapt.sim.runners import CKERNEL_TRACE_S

    monkeypatch.setenv("NEUROADAPT_CKERNEL_MIN_S", "30")
    assert float(study_compile_env(16)["NEUROADAPT_CKERNEL_MIN_S"]) == 30 / 16
    assert float(study_compile_env(2)["NEUROADAPT_CKERNEL_MIN_S"]) == 15
    assert float(study_compile_env(1000)["NEUROADAPT_CKERNEL_MIN_S"]) == CKERNEL_TRACE_S
    monkeypatch.setenv("NEUROADAPT_CKERNEL_MIN_S", repr(CKERNEL_TRACE_S / 4))
    assert float(study_compile_env(1000)["NEUROADAPT_CKERNEL_MIN_S"]) == CKERNEL_TRACE_S / 4


@pytest.mark.slow
def test_a_sweep_over_gamma_compiles_once(tmp_path):
    """Tasks of one shape share one compiled package: Γ is an input of the compiled step."""
    from neuroadapt.sim import engine

    why = engine.compile_available(__import__("torch").device("cpu"))
    if why is not None:
        pytest.skip(f"compiled engine unavailable here: {why}")
    cfg = config()
    cfg["sim"]["compile"] = True
    res = Study(cfg, tmp_path / "s", grid=["law.Gamma=[1.0, 10.0, 100.0]"], mc=2, draws=DRAWS[:1], seed=SEED,
                workers=1, figures=False).run()
    tasks = res.manifest["tasks"]
    assert [t["status"] for t in tasks] == ["ok"] * 3
    assert all(t["engine"] == "compiled" for t in tasks), tasks
    caches = [t["compile_cache"] for t in tasks]
    # the first task compiles (or finds the package on disk); the other two reuse it in the worker
    assert caches[0] in (None, "disk") and caches[1:] == ["memory", "memory"], caches
