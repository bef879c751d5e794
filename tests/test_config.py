"""Experiment configs: validation errors name the field, resolution fills every default,
resolved configs round-trip, per-member values make one batched sweep, users' blocks plug in."""
from __future__ import annotations

import inspect
from pathlib import Path

import numpy as np
import pytest
import torch

from neuroadapt import registry
from neuroadapt.approximators import Approximator
from neuroadapt.config import build, dump, loads, read, resolve
from neuroadapt.errors import ConfigError
from neuroadapt.runner import execute, jsonable

ROOT = Path(__file__).resolve().parents[1]
SIGMA = ROOT / "configs" / "wingrock_sigma.yaml"
SHIPPED = sorted((ROOT / "configs").glob("wingrock_*.yaml"))


def base(T: float = 0.3) -> dict:
    cfg = read(SIGMA)
    cfg["sim"]["T"] = T
    return cfg


def _metrics(cfg):
    return execute(cfg, progress=False)[2]


# ---------------------------------------------------------------------------- errors name the field
def _set(path, value):
    def f(c):
        cur = c
        keys = path.replace("]", "").replace("[", ".").split(".")
        for k in keys[:-1]:
            cur = cur[int(k)] if k.isdigit() else cur[k]
        last = keys[-1]
        if value is _DROP:
            del cur[last]
        else:
            cur[int(last) if last.isdigit() else last] = value
    return f


_DROP = object()
GAMMA_NOT_PD = np.diag([1.0] * 49 + [-0.5]).tolist()  # 50 features: 49 RBFs + bias
GAMMA_NOT_SYM = (np.eye(50) + np.triu(np.ones((50, 50)), 1)).tolist()

BAD = [
    # (id, mutation, field, text the message must contain)
    ("unknown_term_key", _set("law.terms[1].sgima", 0.1), "law.terms[1].sgima", "unknown key"),
    ("unknown_plant_key", _set("plant.x_0", [1, 0]), "plant.x_0", "takes: W_true, x0"),
    ("unknown_law_key", _set("law.gamma", 10), "law.gamma", "unknown key"),
    ("unknown_sim_key", _set("sim.dtt", 0.01), "sim.dtt", "unknown key"),
    ("unknown_section", _set("simulation", {"T": 1}), "simulation", "unknown section"),
    ("wrong_type_T", _set("sim.T", "ten"), "sim.T", "'ten'"),
    ("wrong_type_bool", _set("network.bias", "yes"), "network.bias", "expected true or false, got 'yes'"),
    ("wrong_type_list", _set("reference.amplitudes", 1.0), "reference.amplitudes", "expected a list of numbers"),
    ("wrong_type_gamma", _set("law.Gamma", "ten"), "law.Gamma", "'ten'"),
    ("wrong_type_exact", _set("law.exact", "no"), "law.exact", "'no'"),
    ("wrong_type_method", _set("sim.method", "rk5"), "sim.method", "'rk5'"),
    ("negative_sigma", _set("law.terms[1].sigma", -0.1), "law.terms[1].sigma", "must be >= 0, got -0.1"),
    ("negative_gamma", _set("law.Gamma", -3.0), "law.Gamma", "-3"),
    ("gamma_not_pd", _set("law.Gamma", GAMMA_NOT_PD), "law.Gamma", "positive definite"),
    ("gamma_not_symmetric", _set("law.Gamma", GAMMA_NOT_SYM), "law.Gamma", "symmetric"),
    ("gamma_wrong_size", _set("law.Gamma", np.eye(3).tolist()), "law.Gamma", "50 features"),
    ("am_not_hurwitz", _set("ref_model", {"type": "linear", "A_m": [[0, 1], [1, -1]], "B_m": [0, 1]}),
     "ref_model.A_m", "Hurwitz"),
    ("negative_zeta", _set("ref_model.zeta", -0.7), "ref_model.zeta", "-0.7"),
    ("network_inputs_ne_states", lambda c: c["network"].update(low=[-2.0] * 3, high=[2.0] * 3), "network",
     "3 != plant state size 2"),
    ("unknown_plant_type", _set("plant.type", "wingrock"), "plant.type", "'wingrock'"),
    ("unknown_term_type", _set("law.terms[1].type", "sigmaa"), "law.terms[1].type", "'sigmaa'"),
    ("unknown_controller_type", _set("controller.type", "mracc"), "controller.type", "'mracc'"),
    ("bad_import_path", _set("network.type", "no_such_module_xyz:Net"), "network.type", "no_such_module_xyz"),
    ("missing_required", _set("reference.omegas", _DROP), "reference.omegas", "required"),
    ("missing_law", _set("law", _DROP), "law", "required by controller 'mrac'"),
    ("missing_T", _set("sim.T", _DROP), "sim.T", "required"),
    ("injected_key", _set("controller.network", {"type": "rbf"}), "controller.network", "top-level"),
    ("bad_q", _set("controller.Q", [[1.0, 0.0], [0.0, -1.0]]), "controller.Q", "positive definite"),
    ("bad_projection", _set("law.projection", {"type": "norm_ball", "radius": -1.0}), "law.projection.radius",
     "-1"),
    ("bad_dead_zone", _set("law.dead_zone", {"e0": 0.1, "widht": 1}), "law.dead_zone.widht", "unknown key"),
    ("per_member_negative", _set("law.terms[1].sigma", [0.01, -0.2]), "law.terms[1].sigma", "-0.2"),
    ("batch_disagrees", lambda c: (c["law"].update(Gamma=[1.0, 2.0]), c["sim"].update(delay=[0, 0, 0])),
     "sim.batch", "law.Gamma has 2, sim.delay has 3"),
    ("batch_given_disagrees", lambda c: (c["law"].update(Gamma=[1.0, 2.0]), c["sim"].update(batch=3)),
     "sim.batch", "law.Gamma has 2"),
    ("hf_cutoff_not_resolved", _set("sim.record_every", 400), "sim.record_every", "hf_cutoff"),
    ("control_period_not_multiple", _set("sim.control_period", 0.0015), "sim.control_period", "0.0015"),
    ("negative_block_size", _set("sim.block_size", -4), "sim.block_size", "got -4"),
    ("float_block_size", _set("sim.block_size", 2.5), "sim.block_size", "2.5"),
]


@pytest.mark.parametrize("mutate, field, text", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_config_raises_config_error_naming_the_field(mutate, field, text):
    cfg = base()
    mutate(cfg)
    with pytest.raises(ConfigError) as info:
        build(cfg)
    assert info.value.field == field, str(info.value)
    assert text in str(info.value)
    assert str(info.value).startswith(f"{field}: ")


def test_sigma_error_message_is_exact():
    cfg = base()
    cfg["law"]["terms"][1]["sigma"] = -0.1
    with pytest.raises(ConfigError) as info:
        build(cfg)
    assert str(info.value) == "law.terms[1].sigma: must be >= 0, got -0.1"


def test_yaml_scientific_floats_and_duplicate_keys():
    assert loads("dt: 1e-3\nG: 1E4\nn: 7\ns: '1e-3'") == {"dt": 1e-3, "G": 1e4, "n": 7, "s": "1e-3"}
    with pytest.raises(ConfigError) as info:
        loads("sim:\n  T: 1\n  T: 2\n")
    assert info.value.field == "T" and "twice" in str(info.value)
    with pytest.raises(ConfigError) as info:
        loads("plant: [1, 2\n", "cfg.yaml")
    assert info.value.field == "cfg.yaml" and "line" in str(info.value)


# ---------------------------------------------------------------------------- resolution
@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_resolved_config_lists_every_constructor_parameter(path):
    cfg = resolve(path)
    injected = {"plant", "network", "law"}
    for sec, kind in (("plant", "plant"), ("network", "network"), ("controller", "controller"),
                      ("reference", "reference"), ("ref_model", "ref_model"), ("observer", "observer")):
        if sec not in cfg:
            assert sec == "observer", sec
            continue
        obj = registry.lookup(kind, cfg[sec]["type"])
        params = set(registry.parameters(obj)) - injected
        assert set(cfg[sec]) - {"type"} == params, sec
    if "law" in cfg:
        for t in cfg["law"]["terms"]:
            assert set(t) - {"type"} == set(registry.parameters(registry.lookup("law_term", t["type"])))
        assert set(cfg["law"]) == {"Gamma", "terms", "projection", "dead_zone", "exact"}
    else:  # the all-layer MLP controller carries its gains itself
        assert cfg["controller"]["type"] == "nn_mrac"
    sim_params = set(inspect.signature(__import__("neuroadapt").ClosedLoop.simulate).parameters)
    assert build(cfg)[0] is not None
    assert {k for k in cfg["sim"] if k not in ("hf_cutoff", "health_window")} <= sim_params
    assert cfg["sim"]["batch"] == 1 and cfg["sim"]["method"] == "rk4" and cfg["sim"]["hf_cutoff"] == 10.0
    assert resolve(cfg) == cfg  # idempotent


def test_reference_case_matches_its_specification():
    loop, kw = build(SIGMA)
    ctrl = loop.controller
    A_m = torch.tensor([[0.0, 1.0], [-1.0, -1.414]], dtype=torch.float64)
    assert torch.allclose(loop.ref_model.A_m, A_m, atol=1e-15)
    assert torch.allclose(loop.ref_model.B_m, torch.tensor([[0.0], [1.0]], dtype=torch.float64))
    assert torch.allclose(ctrl.K_x, torch.tensor([[1.0, 1.414]], dtype=torch.float64), atol=1e-12)
    assert torch.allclose(ctrl.K_r, torch.tensor([[1.0]], dtype=torch.float64), atol=1e-12)
    assert torch.allclose(A_m.T @ ctrl.P + ctrl.P @ A_m, -torch.eye(2, dtype=torch.float64), atol=1e-12)
    assert ctrl.network.n_features == 50 and ctrl.network.bias
    assert ctrl.law.Gamma.item() == 10.0 and ctrl.law.terms[1].sigma.item() == 0.01
    t = torch.tensor(2.0, dtype=torch.float64)
    assert loop.reference(t).item() == pytest.approx(np.sin(1.0) + 0.5 * np.sin(2.6), abs=1e-15)
    assert kw == {"T": 20.0, "dt": 1e-3, "batch": 1, "method": "rk4", "control_period": None, "delay": None,
                  "bound": 1e8, "record_every": 1, "final_window": 0.2, "record": None, "compile": "auto",
                  "block_size": None, "stream_to": None, "stream_chunk": 256, "chunk_steps": None,
                  "dtype": "float64", "device": "cpu"}
    x0 = loop.initial_state(1)
    assert x0["plant.x"].tolist() == [[1.0, 0.0]] and x0["ref.x_m"].tolist() == [[0.0, 0.0]]
    assert float(x0["ctrl.Theta"].abs().max()) == 0.0


def test_resolved_yaml_round_trip_gives_the_same_run():
    raw = base(T=0.3)
    cfg = resolve(raw)
    text = dump(cfg)
    again = resolve(loads(text))
    assert again == cfg
    m1, m2 = _metrics(raw), _metrics(loads(text))
    assert jsonable(m1) == jsonable(m2)  # bit for bit (NaN -> None so that "not diverged" compares equal)
    assert set(m1) >= {"rms_error", "max_error", "rms_error_final", "max_error_final", "control_rms",
                       "hf_fraction_u", "hf_fraction_uad", "tv_u", "weight_norm_final", "diverged"}


def test_per_member_values_make_one_batched_sweep_equal_to_single_runs():
    raw = base(T=0.25)
    raw["law"]["Gamma"] = [5.0, 20.0]
    raw["law"]["terms"][1]["sigma"] = [0.01, 0.1]
    raw["plant"]["x0"] = [[1.0, 0.0], [0.5, -0.2]]
    raw["sim"]["delay"] = [0.0, 0.002]
    cfg = resolve(raw)
    assert cfg["sim"]["batch"] == 2
    batched = _metrics(cfg)
    for b in range(2):
        single = base(T=0.25)
        single["law"]["Gamma"] = raw["law"]["Gamma"][b]
        single["law"]["terms"][1]["sigma"] = raw["law"]["terms"][1]["sigma"][b]
        single["plant"]["x0"] = raw["plant"]["x0"][b]
        single["sim"]["delay"] = raw["sim"]["delay"][b]
        m = _metrics(single)
        for k in ("rms_error", "max_error", "control_rms", "tv_u", "weight_norm_final"):
            assert batched[k][b] == pytest.approx(m[k][0], rel=1e-12, abs=1e-14), k
    assert batched["rms_error"][0] != pytest.approx(batched["rms_error"][1], rel=1e-3)


# ---------------------------------------------------------------------------- users' blocks
class UserRBF(Approximator):
    """Gaussian RBF on a square grid written from scratch, to be named in a config by import path.

    φ_i(x) = exp(−‖x − c_i‖² / (2 width²)) for centres on the ``n × n`` grid of [low, high]², plus a bias 1.
    """

    def __init__(self, low: float, high: float, n: int, width: float = 1.0):
        super().__init__()
        g = torch.linspace(low, high, n, dtype=torch.float64)
        self.c = torch.cartesian_prod(g, g)
        self.width = width
        self.n_inputs = 2
        self.n_features = n * n + 1

    def features(self, x):
        d2 = ((x.unsqueeze(1) - self.c.unsqueeze(0)) ** 2).sum(-1)
        phi = torch.exp(-d2 / (2 * self.width ** 2))
        return torch.cat([phi, torch.ones_like(phi[:, :1])], dim=1)


def wing_rock_regressor(x):
    """The wing rock uncertainty's regressor [1, x1, x2, |x1| x2, |x2| x2, x1³]."""
    x1, x2 = x[:, 0], x[:, 1]
    return torch.stack([torch.ones_like(x1), x1, x2, x1.abs() * x2, x2.abs() * x2, x1 ** 3], dim=1)


def test_user_network_named_by_import_path_runs_like_the_builtin():
    user = base(T=0.3)
    user["network"] = {"type": f"{__name__}:UserRBF", "low": -2.0, "high": 2.0, "n": 7, "width": 0.8}
    cfg = resolve(user)
    assert cfg["network"] == user["network"]
    loop, _ = build(cfg)
    assert type(loop.controller.network).__name__ == "UserRBF"
    mu, mb = _metrics(user), _metrics(base(T=0.3))
    for k in ("rms_error", "max_error", "control_rms", "weight_norm_final"):
        assert mu[k][0] == pytest.approx(mb[k][0], rel=1e-10), k
    user["network"]["n"] = "seven"
    with pytest.raises(ConfigError) as info:
        build(user)
    assert info.value.field == "network.n" and "integer" in str(info.value)
    user["network"]["n"] = 7
    user["network"]["depth"] = 2
    with pytest.raises(ConfigError) as info:
        build(user)
    assert info.value.field == "network.depth" and "low, high, n, width" in str(info.value)


def test_known_regressor_function_by_import_path_equals_plant_regressor():
    known = base(T=0.3)
    known["network"] = {"type": "known_regressor", "fn": f"{__name__}:wing_rock_regressor", "n_inputs": 2,
                        "n_features": 6}
    exact = base(T=0.3)
    exact["network"] = {"type": "plant_regressor"}
    mk, me = _metrics(known), _metrics(exact)
    assert mk["rms_error"] == me["rms_error"] and mk["weight_norm_final"] == me["weight_norm_final"]
    known["network"]["fn"] = f"{__name__}:no_such_function"
    with pytest.raises(ConfigError) as info:
        build(known)
    assert info.value.field == "network.fn"


def test_nested_blocks_build_like_the_same_block_given_directly():
    direct = base(T=0.2)
    direct["observer"] = {"type": "luenberger", "poles": [-20.0, -25.0]}
    banked = base(T=0.2)
    banked["observer"] = {"type": "bank", "observers": {"lue": {"type": "luenberger", "poles": [-20.0, -25.0]}}}
    cfg = resolve(banked)
    assert cfg["observer"]["observers"]["lue"] == resolve(direct)["observer"]
    md, mb = _metrics(direct), _metrics(banked)
    assert md["rms_error"] == mb["rms_error"] and md["control_rms"] == mb["control_rms"]
    assert md["rms_error"] != _metrics(base(T=0.2))["rms_error"]  # the observer is in the loop
    banked["observer"]["observers"]["lue"]["poles"] = "fast"
    with pytest.raises(ConfigError) as info:
        build(banked)
    assert info.value.field.startswith("observer.observers.lue")
