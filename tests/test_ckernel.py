"""The C kernel (:mod:`neuroadapt.sim.engine.ckernel`): each translated operation against torch, and
the engine against the eager one on the delayed, sampled, diverging case of ``test_engine.py``.

A kernel is built by the system C compiler in about a second, so these tests run in the default suite.
"""
import math

import numpy as np
import pytest
import torch

import neuroadapt as na
from neuroadapt.sim import ClosedLoop, runners
from neuroadapt.sim.engine import ckernel, lift_and_fold, pool_constants
from neuroadapt.sim.engine.graph import trace

from test_engine import GAMMAS, RUN, X0, assert_same_run, small_loop

_aten = torch.ops.aten
needs_cc = pytest.mark.skipif(ckernel.compiler() is None, reason="no C compiler")

N = 256  # the carried pool of the op tests


def _pack(parts, n=N):
    """The results of an op test flattened (as float64) into a pool of ``n`` entries."""
    flat = torch.cat([p.reshape(-1).to(torch.float64) for p in parts])
    assert flat.numel() <= n, flat.numel()
    return torch.cat([flat, torch.zeros(n - flat.numel(), dtype=torch.float64)])


def run_c(fn, x, tmp_path, consts=()):
    """One step of ``(k, k0, pool, *consts) -> (k + 1, fn(pool, *consts))`` traced as the engine traces
    its step and run by the C kernel; returns the new pool."""
    def step(k, k0, pool, *c):
        return k + 1, _pack(fn(pool, *c))

    k = torch.zeros((), dtype=torch.long)
    with torch.no_grad():
        gm = trace(step, k, k.clone(), x, *consts)
        gm, lifted = lift_and_fold(gm)  # the tensor constants become inputs, as in the engine
        gm, pools = pool_constants(gm, 3 + len(consts), lifted)
    src, work = ckernel.generate(gm, (k, k.clone(), x, *consts, *pools), 1)
    so = ckernel.build(src, str(tmp_path / f"k{abs(hash(src))}.so"))
    return ckernel.CKernel(so, work)(0, 1, [x], list(consts) + list(pools))[0]


def check(fn, x, tmp_path, consts=(), tol=0.0):
    want = _pack(fn(x, *consts))
    got = run_c(fn, x, tmp_path, consts)
    both_nan = torch.isnan(want) & torch.isnan(got)
    np.testing.assert_allclose(got[~both_nan].numpy(), want[~both_nan].numpy(), rtol=tol, atol=tol)
    assert torch.equal(torch.isnan(want), torch.isnan(got))


X = torch.tensor([0.3, -1.7, 2.5, -0.0, 4.0, -3.25, 0.75, 1.5, -2.0, 5.5, -0.6, 0.1], dtype=torch.float64)
PAD = torch.cat([X, torch.zeros(N - X.numel(), dtype=torch.float64)])


@needs_cc
@pytest.mark.parametrize("name,fn", [
    ("views and broadcasting", lambda p: [p[:12].reshape(3, 4).t() * p[:4].reshape(1, 4).t(),
                                          p[:12].reshape(3, 4)[1:, ::2] + p[:2].unsqueeze(1),
                                          p[:6].reshape(2, 3).expand(2, 2, 3).permute(2, 0, 1) - 1.5]),
    ("unary", lambda p: [p[:12].abs(), torch.sin(p[:12]), torch.cos(p[:12]), torch.exp(p[:6]), torch.tanh(p[:12]),
                         torch.sqrt(p[:12].abs()), -p[:12], torch.sigmoid(p[:12]), torch.round(p[:12] * 2),
                         torch.log(p[:12].abs() + 1), torch.reciprocal(p[:5] + 10), torch.sign(p[:12]), torch.sgn(p[:12])]),
    ("rsub, flip, expm1", lambda p: [1.5 - p[:12], torch.rsub(p[:12], 2.0, alpha=3.0), torch.flip(p[:12].reshape(3, 4), [0]),
                                     torch.flip(p[:12].reshape(3, 4), [-1, 0]), torch.expm1(p[:12] * 1e-3),
                                     torch.log1p(p[:12].abs() * 1e-3)]),
    ("pow special cases", lambda p: [p[:12] ** 2, p[:12] ** 3, p[:12].abs() ** 0.5, (p[:12] + 6) ** -1,
                                     (p[:12] + 6) ** -2, p[:12].abs() ** 1.7]),
    ("integer semantics", lambda p: [torch.floor_divide(p[:12], 0.7), torch.remainder(p[:12], -1.3),
                                     torch.remainder((p[:12] * 4).to(torch.int64), 3),
                                     torch.floor_divide((p[:12] * 4).to(torch.int64), -3)]),
    ("comparisons and logic", lambda p: [p[:12] > 0.5, p[:12] == 1.5, (p[:12] <= 0) & (p[:12] > -2),
                                         ~(p[:12] > 0) | (p[:12] < -3), torch.where(p[:12] > 0, p[:12], -p[:12] * 2),
                                         torch.isfinite(p[:12] / p[3:15])]),
    ("clamp and extrema", lambda p: [p[:12].clamp_min(0.2), p[:12].clamp(-1, 1), p[:12].clamp_max(0.5),
                                     torch.maximum(p[:12], p[12:24] + 0.2), torch.minimum(p[:12], p[1:13])]),
    ("reductions", lambda p: [p[:12].reshape(3, 4).sum(1), p[:12].reshape(3, 4).sum(0, keepdim=True),
                              p[:12].sum(), p[:12].reshape(2, 6).amax(1), p[:12].reshape(4, 3).amin(0),
                              (p[:12] > 1).reshape(3, 4).any(1), (p[:12] > -4).reshape(3, 4).all(1),
                              torch.linalg.vector_norm(p[:12].reshape(3, 4), dim=1),
                              torch.argmax(p[:12].reshape(3, 4), dim=1), p[:12].reshape(3, 4).mean(1)]),
    ("cat, stack, products", lambda p: [torch.cat([p[:3], p[5:7] * 2, p[9:10]]), torch.stack([p[:3], p[3:6]], 1),
                                        p[:12].reshape(3, 4) @ p[:4].reshape(4, 1),
                                        p[:6].reshape(2, 3) @ p[:12].reshape(3, 4),
                                        p[:40].reshape(2, 20) @ p[:40].reshape(20, 2),
                                        torch.bmm(p[:12].reshape(2, 2, 3), p[:12].reshape(2, 3, 2))]),
    ("view backward", lambda p: [_aten.select_backward(p[:4], [3, 4], 0, 1), _aten.select_backward(p[:3], [3, 4], 1, -1),
                                 _aten.slice_backward(p[:6].reshape(3, 2), [3, 5], 1, 1, 5, 2),
                                 _aten.slice_backward(p[:8].reshape(2, 4), [3, 4], 0, -2, 9223372036854775807, 1)]),
    ("indexing", lambda p: [p[:12].reshape(3, 4)[torch.tensor([2, 0, -1])],
                            p[:12].reshape(3, 4)[torch.tensor([1, 2]), torch.tensor([3, 0])],
                            torch.gather(p[:12].reshape(3, 4), 1, torch.tensor([[0, 3], [1, 1], [2, 0]])),
                            torch.index_select(p[:12].reshape(3, 4), 1, torch.tensor([3, 1])),
                            torch.arange(5, dtype=torch.float64) * p[0], torch.ones_like(p[:3]) * 7,
                            torch.full((2,), -2.5, dtype=torch.float64)]),
])
def test_each_operation_equals_torch(name, fn, tmp_path):
    """Each translated operation gives torch's values: bit for bit where the arithmetic is the same, to
    a few ulps for libm's transcendental functions and sums in another order."""
    tol = 1e-14 if name in ("unary", "pow special cases", "reductions", "cat, stack, products",
                            "rsub, flip, expm1") else 0.0
    check(fn, PAD, tmp_path, tol=tol)


@needs_cc
def test_nan_propagation_follows_torch(tmp_path):
    """NaN through maximum, amax, clamp, argmax and sign as torch has it (propagated, first NaN wins)."""
    x = PAD.clone()
    x[2] = float("nan")
    check(lambda p: [torch.maximum(p[:6], p[6:12]), p[:12].reshape(3, 4).amax(1), p[:6].clamp(-1, 1),
                     torch.argmax(p[:12].reshape(3, 4), dim=1), torch.sign(p[:6]), torch.sgn(p[:6])], x, tmp_path)


@needs_cc
@needs_cc
@pytest.mark.parametrize("bounds", ["both", "min", "max"])
def test_clamp_with_tensor_bounds_rounds_as_torch_including_signed_zeros_and_nan(bounds, tmp_path):
    """``clamp(x, min=lo, max=hi)`` with tensors: every triple of NaN, -2, -0, +0, 1, inf, and bounds
    broadcast against ``x``.  The sign of a zero result where two operands tie (-0 against +0) is not
    compared: torch's own vectorized and scalar loops give different signs there."""
    v = torch.tensor([float("nan"), -2.0, -0.0, 0.0, 1.0, float("inf")], dtype=torch.float64)
    x, lo, hi = (g.reshape(-1) for g in torch.meshgrid(v, v, v, indexing="ij"))
    kw = {"both": lambda a, b: dict(min=a, max=b), "min": lambda a, b: dict(min=a),
          "max": lambda a, b: dict(max=b)}[bounds]
    pool = torch.cat([x, torch.zeros(N - x.numel(), dtype=torch.float64)])
    got = run_c(lambda p, a, b: [p[:x.numel()].clamp(**kw(a, b))], pool, tmp_path, consts=(lo, hi))[:x.numel()]
    want = x.clamp(**kw(lo, hi))
    assert torch.equal(got.isnan(), want.isnan())
    ok = ~want.isnan()
    assert torch.equal(got[ok], want[ok])
    tie = (want == 0) & ((x == lo) | (x == hi) | (lo == hi))
    assert torch.equal(torch.signbit(got[ok & ~tie]), torch.signbit(want[ok & ~tie]))
    # broadcast: a row of lower bounds, a column of upper ones
    row, col = X[:4].clone(), X[4:7].reshape(3, 1).abs()
    check(lambda p, a, b: [p[:12].reshape(3, 4).clamp(**kw(a, b))], PAD, tmp_path, consts=(row, col))


def test_an_untranslated_operation_is_named():
    def step(k, k0, pool):
        w, v = torch.linalg.eigh(pool[:4].reshape(2, 2))
        return k + 1, _pack([w, v])

    k = torch.zeros((), dtype=torch.long)
    gm = trace(step, k, k.clone(), PAD)
    # named with the block line that made it
    with pytest.raises(ckernel.UnsupportedOp, match=r"eigenvectors.*eigh.*in step, \S*test_ckernel.py:\d+: w, v = torch"):
        ckernel.generate(gm, (k, k.clone(), PAD), 1)


@needs_cc
def test_writes_into_the_steps_own_buffer_follow_program_order(tmp_path):
    """``dx[:, j] = v`` (``copy_`` into a buffer the step made): broadcast, cast, readers before the
    write see the old values and readers after it the new ones; a write into an input is refused."""
    def fn(p):
        x = p[:12].reshape(3, 4)
        dx = torch.zeros_like(x)
        before = dx[:, 1] + 1.0
        dx[:, 1] = x[:, 2]
        dx[:, 3] = x[0, 0]  # broadcast from one element
        dx[2] = torch.tensor([1, 2, 3, 4])  # int64 into float64
        after = dx[:, 1] * 2.0
        return [dx, before, after]

    check(fn, PAD, tmp_path)

    def writes_input(k, k0, pool):
        pool[:2].copy_(pool[2:4])
        return k + 1, pool * 1.0

    k = torch.zeros((), dtype=torch.long)
    gm = trace(writes_input, k, k.clone(), PAD.clone())
    with pytest.raises(ckernel.UnsupportedOp, match="a write into an input"):
        ckernel.generate(gm, (k, k.clone(), PAD.clone()), 1)


@needs_cc
def test_linear_solves_are_torchs_bit_for_bit(tmp_path):
    """``torch.linalg.solve`` in the C kernel is LAPACK's ``?getrf`` + ``?getrs`` as torch calls them: the
    same bits for a matrix right-hand side, a vector one, a batch, a batch broadcast against one
    matrix, a strided (transposed) matrix, 1 x 1 and float32; a singular matrix raises as torch does."""
    g = torch.Generator().manual_seed(11)
    x = torch.randn(N, generator=g, dtype=torch.float64)

    def fn(p):
        A = p[:16].reshape(4, 4) + 4 * torch.eye(4, dtype=torch.float64)
        Ab = p[16:52].reshape(4, 3, 3)
        return [torch.linalg.solve(A, p[52:60].reshape(4, 2)), torch.linalg.solve(A, p[60:64]),
                torch.linalg.solve(Ab, p[64:76].reshape(4, 3)), torch.linalg.solve(Ab[0], p[76:88].reshape(4, 3, 1)),
                torch.linalg.solve(A.T, p[88:92]), torch.linalg.solve(p[92:93].reshape(1, 1), p[93:95].reshape(1, 2)),
                torch.linalg.solve(A.float(), p[60:64].float())]

    want = _pack(fn(x))
    got = run_c(fn, x, tmp_path)
    assert torch.equal(got, want)
    with pytest.raises(torch.linalg.LinAlgError, match="singular"):
        run_c(lambda p: [torch.linalg.solve(p[:4].reshape(2, 2) * 0, p[4:6])], x, tmp_path)


@needs_cc
def test_min_and_max_with_indices_follow_torch_on_ties_and_nan(tmp_path):
    """``x.min(dim)`` / ``x.max(dim)``: the first extreme value and its index, the first NaN winning."""
    x = torch.tensor([3.0, 1.0, 1.0, 2.0, float("nan"), 0.5, float("nan"), 4.0, -1.0, -1.0, 7.0, 7.0], dtype=torch.float64)
    pool = torch.cat([x, torch.zeros(N - x.numel(), dtype=torch.float64)])

    def fn(p):
        m = p[:12].reshape(3, 4)
        out = []
        for f in (torch.min, torch.max):
            for d in (0, 1):
                v, i = f(m, d)
                vk, ik = f(m, d, keepdim=True)
                out += [v, i, vk, ik]
        v, i = torch.min(p[:12].reshape(3, 4).T[:, 1:], 1)  # strided, NaN-free rows
        return out + [v, i, *torch.max(p[8:12].to(torch.int64), 0)]

    check(fn, pool, tmp_path)


@needs_cc
def test_determinants_are_torchs_bit_for_bit(tmp_path):
    """``torch.linalg.det`` in the C kernel: LAPACK ``?getrf`` of ``A`` (of ``Aᵀ`` where ``A`` is contiguous,
    as torch does), the pivots' sign times the diagonal's product — the same bits for a batch, a
    transposed (strided) matrix, a singular one, 1 x 1 and float32."""
    g = torch.Generator().manual_seed(5)
    x = torch.randn(N, generator=g, dtype=torch.float64) * 3

    def fn(p):
        Ab = p[:64].reshape(4, 4, 4)
        return [torch.linalg.det(Ab), torch.linalg.det(Ab[1].T), torch.linalg.det(p[64:73].reshape(3, 3) * 0),
                torch.linalg.det(p[73:74].reshape(1, 1)), torch.linalg.det(Ab.float()),
                torch.linalg.det(p[80:116].reshape(6, 6))]

    want = _pack(fn(x))
    assert torch.equal(run_c(fn, x, tmp_path), want)


@needs_cc
def test_eigenvalues_are_torchs_bit_for_bit(tmp_path):
    """``eigvalsh`` in the C kernel is LAPACK's ``?syevd`` as torch calls it: the same bits, for a batch of
    Gram matrices (positive semi-definite, rank-deficient ones among them, as concurrent learning's
    stack makes them), a non-symmetric matrix (only one triangle is read: ``UPLO`` L and U), a
    1 x 1 matrix, a strided (transposed) input and float32."""
    g = torch.Generator().manual_seed(7)
    x = torch.randn(N, generator=g, dtype=torch.float64)

    def fn(p):
        Z = p[:60].reshape(2, 5, 6)
        G = Z.transpose(1, 2) @ Z  # (2, 6, 6), rank 5
        Gs = G.unsqueeze(1) - (p[60:66].reshape(6, 1) * p[66:72]).reshape(1, 1, 6, 6) * torch.arange(3.0).reshape(1, 3, 1, 1)
        M = p[72:88].reshape(4, 4)
        return [torch.linalg.eigvalsh(G), torch.linalg.eigvalsh(Gs), torch.linalg.eigvalsh(M),
                torch.linalg.eigvalsh(M, UPLO="U"), torch.linalg.eigvalsh(M.T), torch.linalg.eigvalsh(p[:1].reshape(1, 1)),
                torch.linalg.eigvalsh(M.float())]

    want = _pack(fn(x))
    got = run_c(fn, x, tmp_path)
    assert torch.equal(got, want)


@needs_cc
def test_c_kernel_matches_eager_with_delay_zoh_and_divergence(monkeypatch, tmp_path):
    """The C kernel on the engine tests' case (per-member delays through the ring buffer, a ZOH of 2 dt,
    one member frozen at the divergence bound, record slots across calls) equals the eager engine."""
    monkeypatch.setenv("NEUROADAPT_CACHE_DIR", str(tmp_path))
    eager = small_loop().simulate(**RUN, compile=False)
    ck = small_loop().simulate(**RUN, compile="c")
    assert ck.info["engine"] == "ckernel", ck.info
    assert ck.diverged.tolist() == [False, False, True]
    assert_same_run(ck, eager, tol=1e-12)


def gain_loop(gammas):
    net = na.GaussianRBF.grid([-2, -2], [2, 2], 3, width=0.8)
    law = na.AdaptiveLaw(list(gammas), [na.Gradient(), na.SigmaModification(0.01)])
    return ClosedLoop(na.WingRock(x0=torch.tensor(X0, dtype=torch.float64)), na.MRAC(net, law),
                      reference=na.SumOfSines([1.0, 0.5], [0.5, 1.3]),
                      ref_model=na.ReferenceModel.second_order(1.0, 0.707))


@needs_cc
def test_auto_runs_the_c_kernel_after_the_probe_and_reuses_it(monkeypatch, tmp_path):
    """``compile="auto"`` on a small batch: the probe's first eager steps, then the C kernel, equal to the eager
    engine; a changed gain reuses the built kernel (gains are inputs, the graph is the same); the same
    loop again starts on it from the first step (the fingerprint index)."""
    monkeypatch.setenv("NEUROADAPT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("NEUROADAPT_CKERNEL_MIN_S", "1e-6")
    monkeypatch.setattr(ckernel, "_BUILT", {})
    run = dict(T=0.5, dt=1e-3, batch=3, record_every=5)
    eager = gain_loop(GAMMAS).simulate(**run, compile=False)
    auto = gain_loop(GAMMAS).simulate(**run, compile="auto")
    a = auto.info["auto"]
    assert auto.info["engine"] == "ckernel" and a["decision"] == "C kernel", a
    # a threshold of 1 µs: the first timed steps already show that the kernel pays
    assert a["ckernel_at_step"] == runners.AUTO_EARLY_STEPS and a["ckernel_cache"] is None, a
    assert_same_run(auto, eager, tol=1e-12)
    other = gain_loop([7.0, 3.0, 40.0]).simulate(**run, compile="auto")
    assert other.info["engine"] == "ckernel" and other.info["auto"]["ckernel_cache"] == "memory", other.info
    assert_same_run(other, gain_loop([7.0, 3.0, 40.0]).simulate(**run, compile=False), tol=1e-12)
    again = gain_loop(GAMMAS).simulate(**run, compile="auto")
    assert again.info["auto"]["ckernel_at_step"] == 0 and "fingerprint index" in again.info["auto"]["decision"]
    assert_same_run(again, eager, tol=1e-12)
    # a new process finds the library on disk
    monkeypatch.setattr(ckernel, "_BUILT", {})
    disk = gain_loop(GAMMAS).simulate(**run, compile="c")
    assert disk.info["compile_cache"] == "disk", disk.info


@needs_cc
def test_a_zero_threshold_runs_the_c_kernel_from_the_first_step_cached_or_not(monkeypatch, tmp_path):
    """``NEUROADAPT_CKERNEL_MIN_S=0`` (the suite's setting): no probe, so a run's bits are the C kernel's
    whether its kernel was built before (fingerprint index) or not (trace at step 0)."""
    monkeypatch.setenv("NEUROADAPT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("NEUROADAPT_CKERNEL_MIN_S", "0")
    monkeypatch.setattr(ckernel, "_BUILT", {})
    run = dict(T=0.3, dt=1e-3, batch=3, record_every=3)
    cold = gain_loop(GAMMAS).simulate(**run, compile="auto")
    warm = gain_loop(GAMMAS).simulate(**run, compile="auto")
    c = gain_loop(GAMMAS).simulate(**run, compile="c")
    assert cold.info["auto"]["ckernel_at_step"] == 0 and cold.info["auto"]["ckernel_cache"] is None, cold.info
    assert warm.info["auto"]["ckernel_at_step"] == 0 and "fingerprint index" in warm.info["auto"]["decision"]
    for res in (cold, warm):
        assert res.info["engine"] == "ckernel"
        for k in c.trajectory.signals:
            np.testing.assert_array_equal(res.trajectory[k], c.trajectory[k], err_msg=k)


def test_auto_stays_eager_when_the_c_kernel_would_not_pay(monkeypatch):
    monkeypatch.setenv("NEUROADAPT_CKERNEL_MIN_S", "1e9")
    res = gain_loop(GAMMAS).simulate(T=0.3, dt=1e-3, batch=3, compile="auto")
    assert res.info["engine"] == "eager" and res.info["auto"]["decision"].startswith("eager: short run")


def test_c_kernel_without_a_compiler_falls_back_to_eager_with_one_warning(monkeypatch):
    monkeypatch.setattr(ckernel, "compiler", lambda: None)
    with pytest.warns(RuntimeWarning, match="C kernel unavailable .*no C compiler"):
        res = gain_loop(GAMMAS).simulate(T=0.05, dt=1e-3, batch=3, compile="c")
    assert res.info["engine"] == "eager" and "no C compiler" in res.info["fallback"]


def test_compile_option_accepts_c_and_names_the_choices():
    from neuroadapt.errors import ConfigError
    from neuroadapt.sim.spec import EngineOptions

    assert EngineOptions(compile="c").compile == "c"
    with pytest.raises(ConfigError, match="'auto', true, false or 'c'"):
        EngineOptions(compile="fast")


def test_literals_are_exact():
    for v in (0.1, -1e-300, 1.0 / 3.0, 2.0 ** 60, math.pi):
        assert float.fromhex(ckernel._literal(v, torch.float64).strip("()")) == v
