"""The step recorder (:mod:`neuroadapt.sim.engine.tracer`) against ``make_fx``, the tracer it replaces:
the same graph (code and constants) for the ops the engine meets and for a shipped config's step; the
refusals (a value read into Python, a write into a block's tensor); and a cold trace that does not
import the compiler stack."""
import os
import subprocess
import sys
import warnings

import pytest
import torch
from torch.fx.experimental.proxy_tensor import make_fx

from neuroadapt.config import build, resolve
from neuroadapt.sim.engine import compiled, ckernel
from neuroadapt.sim.engine.graph import DECOMPOSITIONS, trace
from neuroadapt.sim.engine.tracer import DataDependentError, TraceError, record

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

W = torch.tensor([[0.5, -1.0], [2.0, 0.25], [-0.75, 1.5]], dtype=torch.float64)
C = torch.tensor(2.0, dtype=torch.float64)


def step(k, k0, *pools):
    """What a step does at the dispatcher: constants, ``torch.tensor`` literals, a decomposed matmul,
    several outputs, factory functions, an in-place op on a fresh tensor, an input returned as is."""
    x, v = pools
    y = torch.nn.functional.linear(x, W)
    z = y * C + torch.tensor(3.0, dtype=torch.float64) + k.to(torch.float64)
    a, b, _ = z.split(1, dim=1)
    m = z.max(dim=1)
    x2 = x.clone()
    x2.add_(1.0)
    zeros = torch.zeros_like(v) + v.sum()
    ones = torch.ones(2, dtype=torch.float64)
    return (k + 1, a, b, m.values, m.indices, x2, x, zeros, torch.cat([ones, v[:2]]))


def _args(seed):
    g = torch.Generator().manual_seed(seed)
    k = torch.tensor(seed, dtype=torch.long)
    return (k, k.clone(), torch.randn(4, 2, generator=g, dtype=torch.float64),
            torch.randn(5, generator=g, dtype=torch.float64))


def _make_fx(f, *args):
    with torch.no_grad():
        return make_fx(f, tracing_mode="fake", decomposition_table=DECOMPOSITIONS, _allow_non_fake_inputs=True)(*args)


def _same_graph(gm, ref):
    assert gm.code == ref.code
    for n in ref.graph.nodes:
        if n.op == "get_attr":
            assert torch.equal(getattr(gm, n.target), getattr(ref, n.target)), n.target


def test_the_recorded_graph_is_make_fx_s_and_replays_the_function_on_other_inputs():
    args = _args(0)
    gm = trace(step, *args)
    _same_graph(gm, _make_fx(step, *args))
    ops = {str(n.target) for n in gm.graph.nodes if n.op == "call_function"}
    assert "aten.mm.default" not in ops  # DECOMPOSITIONS: the small product as a broadcast sum
    assert "aten.detach.default" not in ops  # no detach of the factory outputs
    new = _args(7)
    for got, want in zip(gm(*new), step(*new)):
        assert torch.equal(got, torch.as_tensor(want))


def test_placeholders_are_named_as_make_fx_names_them():
    def f(x, y):
        return (x * y,)
    args = (torch.ones(3), torch.full((3,), 2.0))
    _same_graph(record(f, *args), _make_fx(f, *args))


def test_a_value_read_into_python_is_refused_and_a_constant_s_value_is_not():
    def branch(x):
        return (x * 2,) if bool(x.sum() > 0) else (x,)

    with pytest.raises(DataDependentError, match="_local_scalar_dense"):
        record(branch, torch.ones(3))
    with pytest.raises(DataDependentError):
        record(lambda x: (x * float(x[0]),), torch.ones(3))
    gm = record(lambda x: (x * C.item(),), torch.ones(3))  # a constant: its value is the graph's
    assert torch.equal(gm(torch.ones(3))[0], torch.full((3,), 2.0))


def test_a_write_into_a_block_s_tensor_is_refused_and_leaves_it_unchanged():
    buf = torch.zeros(3)

    def f(x):
        buf.add_(x)
        return (buf * 2,)

    def through_a_view(x):
        buf[:2].mul_(x[0])
        return (x,)

    with pytest.raises(TraceError, match="add_"):
        record(f, torch.ones(3))
    with pytest.raises(TraceError, match="mul_"):
        record(through_a_view, torch.full((3,), 2.0))
    assert torch.equal(buf, torch.zeros(3))
    fresh = record(lambda x: (torch.zeros(3).add_(x),), torch.ones(3))  # the step's own tensor: fine
    assert torch.equal(fresh(torch.full((3,), 2.0))[0], torch.full((3,), 2.0))


def test_analytic_sines_records_its_derivatives_and_keeps_its_eager_memo():
    """``AnalyticSines`` compares ``float(t)`` for its memo when eager; while a step is recorded it computes
    instead, so the recorded graph follows ``t`` (replayed at another instant, it equals the eager call)."""
    from neuroadapt.reference.analytic import AnalyticSines

    ref = AnalyticSines([1.0, 0.5], [0.5, 1.3], phase=[0.0, 0.3], channels=2)

    def f(t):
        return (ref(t), ref.derivatives(t, 3))

    gm = record(f, torch.tensor(0.7, dtype=torch.float64))
    assert ref._memo is None  # nothing memoised while recording
    t2 = torch.tensor(1.9, dtype=torch.float64)
    want_r, want_d = f(t2)
    got_r, got_d = gm(t2)
    assert torch.equal(got_r, want_r) and torch.equal(got_d, want_d)
    assert ref._memo is not None and ref._memo[0] == 1.9  # the eager calls used (and set) the memo


def _step_of(config, monkeypatch):
    """The shipped config's flat step and its example inputs, as the engine traces them."""
    seen = {}

    def capture(f, *args):
        seen.update(f=f, args=args)
        return trace(f, *args)

    monkeypatch.setattr(compiled, "trace", capture)
    cfg = resolve(os.path.join(ROOT, "configs", config))
    cfg["sim"]["T"] = 0.01
    loop, kw = build(cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loop.simulate(**dict(kw, T=0.01, compile="c"))
    return seen["f"], seen["args"]


@pytest.mark.parametrize("config", ["wingrock_sigma.yaml", "wingrock_luenberger.yaml"])
def test_a_shipped_step_records_to_make_fx_s_graph(config, monkeypatch, tmp_path):
    monkeypatch.setenv("NEUROADAPT_CACHE_DIR", str(tmp_path))
    f, args = _step_of(config, monkeypatch)
    gm = record(f, *args, decompositions=DECOMPOSITIONS)
    _same_graph(gm, _make_fx(f, *args))


_COLD = r"""
import sys, warnings
from neuroadapt.config import build, resolve
cfg = resolve(sys.argv[1]); cfg["sim"]["T"] = 0.3
loop, kw = build(cfg)
with warnings.catch_warnings():
    warnings.simplefilter("error")  # a C kernel that fell back would warn
    r = loop.simulate(**dict(kw, T=0.3, compile="c"))
assert r.info["engine"] == "ckernel", r.info
loaded = sorted(m for m in ("torch._dynamo", "torch._inductor", "sympy") if m in sys.modules)
print(",".join(loaded) or "none")
"""


@pytest.mark.skipif(ckernel.compiler() is None, reason="no C compiler")
def test_a_cold_c_kernel_run_imports_neither_dynamo_nor_inductor(tmp_path):
    env = dict(os.environ, NEUROADAPT_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", _COLD, os.path.join(ROOT, "configs", "wingrock_sigma.yaml")],
                         env=env, cwd=str(tmp_path), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "none"
    assert any(p.startswith("ckernel-") for p in os.listdir(tmp_path))  # it did trace and build
