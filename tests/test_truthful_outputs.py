"""Metrics tell the truth; nothing computed is lost; shipped configs never meet a traceback.

* tracking metrics with an observer in the loop come from the plant's state (checked against the
  recorded ``plant.x`` and ``ref.x_m``), the estimation error is its own metric;
* a member that diverges at once reports ``nan``, never 0; the CLI counts diverged members and exits 1
  when all did;
* ``hf_fraction`` of a record too short for its cutoff is ``nan`` with a note; the excitation λ_min is
  never negative; ``metrics.json`` carries each member's own parameter values;
* ``T`` that is not a multiple of ``dt`` is rounded, and the real horizon is the resolved ``T``;
* a record that would not fit in memory is refused before the run, naming ``record_every`` and
  ``stream_to``; a long run says so on stderr;
* random mutations of every shipped config give a result or a one-line error, never a traceback.
"""
from __future__ import annotations

import copy
import glob
import json
import logging
import math
import os

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from neuroadapt import cli
from neuroadapt.analysis import window_excitation
from neuroadapt.config import prepare, read, resolve
from neuroadapt.runner import execute, run_to_dir

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = sorted(glob.glob(os.path.join(ROOT, "configs", "*.yaml")))


def _short(path, T=1.0):
    cfg = read(path)
    cfg["sim"]["T"] = T
    return cfg


def test_tracking_metrics_with_an_observer_are_of_the_plant_not_the_estimate():
    cfg = _short(os.path.join(ROOT, "configs", "wingrock_luenberger.yaml"), T=1.0)
    cfg["sim"]["record"] = ["obs.xhat"]
    _, res, m = execute(cfg, progress=False)
    tr = res.trajectory
    x, xm, xh = tr["plant.x"], tr["ref.x_m"], tr["obs.xhat"]
    true_rms = np.sqrt((np.sum((x - xm) ** 2, axis=-1)[1:]).mean(0))
    est_rms = np.sqrt((np.sum((xh - x) ** 2, axis=-1)[1:]).mean(0))
    ctrl_rms = np.sqrt((np.sum((xh - xm) ** 2, axis=-1)[1:]).mean(0))
    assert m["rms_error"] == pytest.approx(true_rms.tolist(), rel=1e-12)
    assert m["rms_estimation_error"] == pytest.approx(est_rms.tolist(), rel=1e-12)
    assert abs(m["rms_error"][0] - ctrl_rms[0]) > 1e-3, "the estimate's error differs from the plant's here"
    assert m["max_error"][0] == pytest.approx(np.linalg.norm(x - xm, axis=-1)[1:].max(), rel=1e-12)
    assert res.info["tracking_error"].startswith("x - x_m")


def test_without_an_observer_the_metrics_have_no_estimation_error():
    _, res, m = execute(_short(os.path.join(ROOT, "configs", "wingrock_sigma.yaml"), T=0.2), progress=False)
    assert "rms_estimation_error" not in m and res.info["tracking_error"] == "controller e"


def _diverging(T=0.05):
    return {"plant": {"type": "wing_rock", "x0": [[1.0, 0.0], [1e9, 0.0]]},
            "network": {"type": "rbf", "low": [-2, -2], "high": [2, 2], "n": 3, "width": 0.8},
            "law": {"Gamma": 10.0}, "controller": {"type": "mrac"},
            "reference": {"type": "sine"}, "ref_model": {"type": "second_order"},
            "sim": {"T": T, "dt": 0.01, "bound": 1e6}}


def test_a_member_diverging_at_once_reports_nan_never_zero():
    _, res, m = execute(_diverging(), progress=False)
    assert m["diverged"] == [False, True]
    assert m["rms_error"][0] > 0 and math.isnan(m["rms_error"][1]) and math.isnan(m["max_error"][1])
    # the one command it received (step 0, before the guard froze it) is measured, not reported as 0
    assert m["control_rms"][1] > 1e8


def test_cli_counts_diverged_members_and_exits_1_when_all_did(tmp_path, capsys):
    cfg = _diverging()
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(cfg))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "a"), "--no-figures"]) == 0
    assert "1 of 2 member(s) diverged" in capsys.readouterr().out
    doc = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert doc["rms_error"][1] is None and doc["info"]["diverged_count"] == 1
    cfg["plant"]["x0"] = [[1e9, 0.0], [2e9, 0.0]]
    path.write_text(yaml.safe_dump(cfg))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "b"), "--no-figures"]) == 1
    cap = capsys.readouterr()
    assert "every member diverged" in cap.err and len(cap.err.strip().splitlines()) == 1
    assert (tmp_path / "b" / "metrics.json").exists(), "the outputs are still written"


@pytest.mark.slow  # over 15 s on 2 cores
def test_hf_fraction_of_a_record_shorter_than_its_cutoff_is_nan_with_a_note():
    _, res, m = execute(_short(os.path.join(ROOT, "configs", "wingrock_sigma.yaml"), T=0.5), progress=False)
    assert math.isnan(m["hf_fraction_u"][0])
    assert any("hf_fraction_u" in n and "not resolved" in n for n in res.info["notes"])
    _, res, m = execute(_short(os.path.join(ROOT, "configs", "wingrock_sigma.yaml"), T=2.0), progress=False)
    assert 0 <= m["hf_fraction_u"][0] <= 1 and not res.info["notes"]


def test_excitation_of_a_never_excited_feature_is_zero_not_negative_noise():
    dt = 1e-3
    t = np.arange(0, 4, dt)
    phi = np.stack([np.sin(t), np.cos(t), 1e-9 * np.exp(-50 * t)], axis=1)[:, None, :]  # (N, 1, 3)
    _, lam = window_excitation(phi, dt, window=1.0)
    assert (lam >= 0).all() and lam.min() == 0.0


def test_metrics_json_records_each_members_parameter_values(tmp_path):
    cfg = _short(os.path.join(ROOT, "configs", "wingrock_sigma.yaml"), T=0.2)
    cfg["law"]["Gamma"] = [1.0, 10.0, 100.0]
    cfg["law"]["terms"][1]["sigma"] = [0.0, 0.01, 0.1]
    out = run_to_dir(cfg, tmp_path / "o", figures=False, progress=False)
    doc = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert doc["member_params"] == {"law.Gamma": [1.0, 10.0, 100.0], "law.terms[1].sigma": [0.0, 0.01, 0.1]}
    assert out.metrics["member_params"]["law.Gamma"][2] == 100.0


def test_T_not_a_multiple_of_dt_is_rounded_and_the_real_horizon_written():
    cfg = _short(os.path.join(ROOT, "configs", "wingrock_sigma.yaml"))
    cfg["sim"].update(T=0.0155, dt=0.01)
    res = resolve(cfg)
    assert res["sim"]["T"] == pytest.approx(0.02) and resolve(res)["sim"]["T"] == res["sim"]["T"]
    exp = prepare(cfg)
    assert exp.spec.n_steps == 2
    result = exp.run()
    assert result.trajectory.t[-1] == pytest.approx(0.02)


def test_a_record_too_large_for_memory_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("NEUROADAPT_RECORD_MAX_BYTES", str(10 * 2 ** 20))
    cfg = _short(os.path.join(ROOT, "configs", "wingrock_sigma.yaml"), T=100.0)
    path = tmp_path / "big.yaml"
    path.write_text(yaml.safe_dump(cfg))
    called = []
    from neuroadapt.sim import engine

    monkeypatch.setattr(engine.StepProgram, "step", lambda *a, **k: called.append(1))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "sim.record_every" in err and "sim.stream_to" in err and len(err.strip().splitlines()) == 1
    assert not called and not (tmp_path / "o").exists()


def test_a_long_run_is_announced_on_stderr(monkeypatch, caplog):
    from neuroadapt.sim import loop as _loop

    monkeypatch.setattr(_loop, "LONG_RUN_S", 1e-6)
    logger = logging.getLogger("neuroadapt")
    logger.addHandler(caplog.handler)  # the CLI's handler stops propagation to the root logger
    try:
        with caplog.at_level(logging.WARNING, logger="neuroadapt.sim"):
            prepare(_short(os.path.join(ROOT, "configs", "wingrock_sigma.yaml"), T=0.3)).run()
    finally:
        logger.removeHandler(caplog.handler)
    assert any("estimated to take" in r.getMessage() for r in caplog.records)


# ---------------------------------------------------------------------------- mutations of shipped configs
def _paths(obj, prefix=()):
    """Every (path, value) in a nested config."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield prefix + (k,), v
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield prefix + (i,), v
            yield from _paths(v, prefix + (i,))


def _mutate(cfg, path, how):
    cfg = copy.deepcopy(cfg)
    parent = cfg
    for p in path[:-1]:
        parent = parent[p]
    key = path[-1]
    old = parent[key]
    if how == "drop":
        if isinstance(parent, dict):
            del parent[key]
        else:
            parent.pop(key)
    elif how == "nan":
        parent[key] = float("nan")
    elif how == "inf":
        parent[key] = float("-inf")
    elif how == "string":
        parent[key] = "x" + str(old)[:10]
    elif how == "list":
        parent[key] = [old, old]
    elif how == "mapping":
        parent[key] = {"a": old}
    elif how == "null":
        parent[key] = None
    elif how == "bool":
        parent[key] = True
    elif how in ("negate", "huge", "zero", "half"):
        f = {"negate": -1.0, "huge": 1e12, "zero": 0.0, "half": 0.5}[how]
        if isinstance(old, bool) or not isinstance(old, (int, float)):
            parent[key] = f
        else:
            parent[key] = old * f if how != "half" else (old * 0.5 if isinstance(old, float) else old // 2)
    return cfg


MUTATIONS = ["drop", "nan", "inf", "string", "list", "mapping", "null", "bool", "negate", "huge", "zero", "half"]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_shipped_configs_never_raise_a_traceback(data, tmp_path_factory):
    path = data.draw(st.sampled_from(CONFIGS), label="config")
    cfg = read(path)
    cfg["sim"]["T"] = 0.004
    cfg["sim"]["dt"] = 1e-3
    cfg["sim"]["health_window"] = None
    targets = [p for p, _ in _paths(cfg) if p[:2] not in (("sim", "T"), ("sim", "dt"))]
    target = data.draw(st.sampled_from(targets), label="path")
    how = data.draw(st.sampled_from(MUTATIONS), label="mutation")
    mutant = _mutate(cfg, target, how)
    d = tmp_path_factory.mktemp("m")
    f = d / "m.yaml"
    f.write_text(yaml.safe_dump(mutant, allow_unicode=True))
    import io
    from contextlib import redirect_stderr, redirect_stdout

    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        rc = cli.main(["run", str(f), "--out", str(d / "o"), "--no-figures"])
    text = err.getvalue()
    assert rc in (0, 1, 2), (target, how, text)
    assert "Traceback" not in text
    if rc == 2:
        lines = text.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("neuroadapt run: error: "), (target, how, text)
        assert not (d / "o").exists()


def test_a_key_given_twice_in_a_shipped_config_is_an_error(tmp_path, capsys):
    text = open(CONFIGS[0], encoding="utf-8").read() + "\nsim: {T: 1.0, dt: 0.001}\n"
    f = tmp_path / "dup.yaml"
    f.write_text(text)
    assert cli.main(["run", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "sim: given twice" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["wingrock_luenberger", "wingrock_high_gain"])
def test_every_mutation_of_an_observer_section_is_a_result_or_one_line(name, tmp_path):
    """Exhaustive over the observer keys of the two observer configs (per-member poles or epsilon for a batch
    of one, scalars where lists belong, None inside a list ...)."""
    import io
    from contextlib import redirect_stderr, redirect_stdout

    cfg = read(os.path.join(ROOT, "configs", f"{name}.yaml"))
    cfg["sim"].update(T=0.004, dt=1e-3, health_window=None)
    for i, (target, _) in enumerate(p for p in _paths(cfg) if p[0][0] == "observer"):
        for how in MUTATIONS:
            f = tmp_path / f"m{i}_{how}.yaml"
            f.write_text(yaml.safe_dump(_mutate(cfg, target, how)))
            err = io.StringIO()
            with redirect_stderr(err), redirect_stdout(io.StringIO()):
                rc = cli.main(["run", str(f), "--out", str(tmp_path / f"o{i}_{how}"), "--no-figures"])
            lines = err.getvalue().strip().splitlines()
            assert rc in (0, 1, 2) and "Traceback" not in err.getvalue(), (target, how, err.getvalue())
            if rc == 2:
                assert len(lines) == 1, (target, how, lines)


def test_metrics_json_records_provenance(tmp_path):
    import hashlib
    import socket

    import torch

    cfg = _short(os.path.join(ROOT, "configs", "wingrock_sigma.yaml"), T=0.2)
    run_to_dir(cfg, tmp_path / "o", figures=False, progress=False)
    info = json.loads((tmp_path / "o" / "metrics.json").read_text())["info"]
    assert info["versions"]["torch"] == torch.__version__ and info["versions"]["numpy"] == np.__version__
    from neuroadapt.sim.engine import ckernel

    # the suite's "auto" takes the C kernel after its first 20 steps (tests/conftest.py)
    assert info["engine"] == ("ckernel" if ckernel.compiler() else "eager"), info
    assert info["dtype"] == "float64" and info["device"] == "cpu"
    assert info["host"] == socket.gethostname()
    text = (tmp_path / "o" / "config.yaml").read_text(encoding="utf-8")
    assert info["config_sha256"] == hashlib.sha256(text.encode("utf-8")).hexdigest()


def test_trajectory_files_carry_a_format_version_that_load_checks(tmp_path):
    from neuroadapt.errors import ConfigError
    from neuroadapt.sim.trajectory import FORMAT_VERSION, Trajectory

    _, res, _ = execute(_short(os.path.join(ROOT, "configs", "wingrock_sigma.yaml"), T=0.05), progress=False)
    path = str(tmp_path / "t.npz")
    res.trajectory.save(path)
    back = Trajectory.load(path)
    assert back.meta["format_version"] == FORMAT_VERSION
    newer = Trajectory(back.t, {k: back[k] for k in back.signals}, dict(back.meta))
    newer.meta["format_version"] = FORMAT_VERSION + 1
    # written by hand as a newer neuroadapt would: save() stamps the current version, so patch the array
    arrays = dict(np.load(path, allow_pickle=False))
    arrays["__meta__"] = np.array(json.dumps(newer.meta))
    np.savez(str(tmp_path / "n.npz"), **arrays)
    with pytest.raises(ConfigError, match="format version"):
        Trajectory.load(str(tmp_path / "n.npz"))
