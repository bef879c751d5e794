"""Min–max tuning functions (annaswamy_nlp_minmax.md §2.4, §5 item 1) against a brute-force oracle."""
import numpy as np
import pytest
import torch

from neuroadapt.laws.minmax import (brute_force_minmax, concave_cover, dead_zone_error, detect_curvature, lemma31,
                                    lemma33, max_J, minmax_lp, minmax_scalar, vertex_minmax)

TH_MIN, TH_MAX = 400.0, 1.0e4


def T64(x):
    return torch.tensor(x, dtype=torch.float64)


def friction_f(v, th):
    """f(ẋ, θ) = sgn(ẋ) exp(−θ ẋ²) (eq. 9.68); convex in θ for ẋ > 0, concave for ẋ < 0."""
    return np.sign(v) * np.exp(-th * v * v)


def _bf_scalar(f, th_hat, sigma, lo, hi, n=4001):
    grid = np.union1d(np.linspace(lo, hi, n), [th_hat])
    fh = f(th_hat)
    fg = f(grid)
    slopes = np.diff(fg) / np.diff(grid)
    wmax = 2 * np.abs(slopes).max() + 1e-12

    def J(W, T):
        return sigma * (fg[None, :] - fh + W[:, :1] * (th_hat - T[None, :, 0]))

    return brute_force_minmax(J, grid[:, None], [-wmax], [wmax], n_omega=801)


def _friction_cases(n, seed):
    rng = np.random.default_rng(seed)
    v = rng.choice([-1, 1], n) * 10 ** rng.uniform(-3, -1, n)
    th_hat = rng.uniform(TH_MIN, TH_MAX, n)
    sigma = rng.choice([-1.0, 1.0], n)
    return v, th_hat, sigma


def _lemma31_friction(v, th_hat, sigma):
    vt, tht, st = (torch.as_tensor(a, dtype=torch.float64) for a in (v, th_hat, sigma))
    fmin = torch.sign(vt) * torch.exp(-TH_MIN * vt ** 2)
    fmax = torch.sign(vt) * torch.exp(-TH_MAX * vt ** 2)
    fh = torch.sign(vt) * torch.exp(-tht * vt ** 2)
    dfh = -torch.sign(vt) * vt ** 2 * torch.exp(-tht * vt ** 2)
    convex = st * torch.sign(vt) > 0          # σ f convex  <=>  σ sgn(ẋ) = +1
    return lemma31(fmin, fmax, fh, dfh, tht, TH_MIN, TH_MAX, st, convex)


def test_lemma31_equals_brute_force_minmax_on_random_friction_cases():
    v, th_hat, sigma = _friction_cases(120, 0)
    a0, w0 = _lemma31_friction(v, th_hat, sigma)
    for k in range(len(v)):
        f = lambda th, vk=v[k]: friction_f(vk, th)  # noqa: E731
        a_bf, w_bf = _bf_scalar(f, th_hat[k], sigma[k], TH_MIN, TH_MAX)
        scale = abs(f(TH_MAX) - f(TH_MIN)) + 1e-300
        assert abs(a0[k].item() - a_bf) <= 1e-6 * scale, (k, a0[k].item(), a_bf)
        # the closed-form ω attains the min-max value (Lemma 3.2 with equality in the max)
        grid = np.union1d(np.linspace(TH_MIN, TH_MAX, 4001), [th_hat[k]])
        Jmax = (sigma[k] * (f(grid) - f(th_hat[k]) + w0[k].item() * (th_hat[k] - grid))).max()
        assert Jmax <= a0[k].item() + 1e-9 * scale


@pytest.mark.parametrize("name,f,df,lo,hi", [
    ("square", lambda t: t ** 2, lambda t: 2 * t, -1.0, 2.0),
    ("exp", lambda t: np.exp(1.5 * t), lambda t: 1.5 * np.exp(1.5 * t), -1.0, 1.0),
    ("log", lambda t: np.log(t), lambda t: 1 / t, 0.5, 4.0),
])
def test_lemma31_equals_brute_force_for_convex_and_concave_functions(name, f, df, lo, hi):
    rng = np.random.default_rng(1)
    # f convex for square/exp, concave for log
    f_convex = name != "log"
    for _ in range(15):
        th = rng.uniform(lo, hi)
        for s in (-1.0, 1.0):
            conv = torch.tensor([(s > 0) == f_convex])
            a0, w0 = lemma31(T64([f(lo)]), T64([f(hi)]), T64([f(th)]),
                             T64([df(th)]), T64([th]), lo, hi, T64([s]), conv)
            a_bf, w_bf = _bf_scalar(f, th, s, lo, hi)
            scale = abs(f(hi) - f(lo)) + 1.0
            assert abs(a0.item() - a_bf) <= 1e-7 * scale
            assert a0.item() >= 0
            if not conv.item():
                assert a0.item() == 0.0
                assert abs(w0.item() - df(th)) < 1e-12


def test_a0_nonnegative_zero_in_concave_case_and_lemma32_inequality_holds():
    v, th_hat, sigma = _friction_cases(400, 2)
    a0, w0 = _lemma31_friction(v, th_hat, sigma)
    assert (a0 >= 0).all()
    concave = sigma * np.sign(v) < 0
    assert (a0[torch.as_tensor(concave)] == 0).all()
    grid = torch.linspace(TH_MIN, TH_MAX, 3001, dtype=torch.float64)
    vt = torch.as_tensor(v)
    fg = torch.sign(vt)[:, None] * torch.exp(-grid[None, :] * vt[:, None] ** 2)
    fh = torch.sign(vt) * torch.exp(-torch.as_tensor(th_hat) * vt ** 2)
    lhs = max_J(w0, grid, fg, torch.as_tensor(th_hat), fh, torch.as_tensor(sigma))
    span = (fg[:, -1] - fg[:, 0]).abs()
    assert (lhs <= a0 + 1e-9 * span + 1e-300).all()


def test_concave_cover_reproduces_lemma31_on_convex_and_concave_inputs():
    v, th_hat, sigma = _friction_cases(100, 3)
    a31, w31 = _lemma31_friction(v, th_hat, sigma)
    grid = torch.logspace(np.log10(TH_MIN), np.log10(TH_MAX), 600, dtype=torch.float64)
    vt, tht, st = (torch.as_tensor(a) for a in (v, th_hat, sigma))
    fg = torch.sign(vt)[:, None] * torch.exp(-grid[None, :] * vt[:, None] ** 2)
    fh = torch.sign(vt) * torch.exp(-tht * vt ** 2)
    dfh = -torch.sign(vt) * vt ** 2 * torch.exp(-tht * vt ** 2)
    a_c, w_c = concave_cover(grid, fg, tht, fh, dfh, st)
    span = (fg[:, -1] - fg[:, 0]).abs() + 1e-300
    assert ((a_c - a31).abs() <= 1e-9 * span).all()
    convex = st * torch.sign(vt) > 0
    assert torch.allclose(w_c[convex], w31[convex], rtol=1e-9, atol=0)
    assert torch.allclose(w_c[~convex], w31[~convex], rtol=1e-9, atol=0)


def test_concave_cover_matches_brute_force_on_sine():
    lo, hi = 0.0, 2 * np.pi
    grid = torch.linspace(lo, hi, 2001, dtype=torch.float64)
    rng = np.random.default_rng(4)
    th = rng.uniform(lo, hi, 10)
    for s in (-1.0, 1.0):
        tht = torch.as_tensor(th)
        B = len(th)
        fg = torch.sin(grid)[None, :].expand(B, -1)
        a_c, w_c = concave_cover(grid, fg, tht, torch.sin(tht), torch.cos(tht), torch.full((B,), s))
        for k in range(B):
            a_bf, _ = _bf_scalar(np.sin, th[k], s, lo, hi, n=4001)
            assert abs(a_c[k].item() - a_bf) < 3e-6, (s, th[k], a_c[k].item(), a_bf)
            # Lemma 3.2 with the cover's ω on a fine grid
            fine = np.linspace(lo, hi, 20001)
            Jm = (s * (np.sin(fine) - np.sin(th[k]) + w_c[k].item() * (th[k] - fine))).max()
            assert Jm <= a_c[k].item() + 3e-6


def _simplex_problem(rng, m=2):
    V = rng.normal(size=(m + 1, m))
    lam = rng.dirichlet(np.ones(m + 1))
    th_hat = lam @ V
    c = rng.normal(size=m)
    Q = rng.normal(size=(m, m))
    Q = Q @ Q.T

    def f(T):  # convex: exp(cᵀθ) + θᵀQθ
        T = np.atleast_2d(T)
        return np.exp(T @ c) + np.einsum("ni,ij,nj->n", T, Q, T)

    def df(t):
        return np.exp(t @ c) * c + 2 * Q @ t

    return V, th_hat, f, df


def _simplex_samples(V, n=40):
    a = np.linspace(0, 1, n)
    L = np.array([(x, y, 1 - x - y) for x in a for y in a if x + y <= 1 + 1e-12])
    return L @ V


def test_lemma33_equals_brute_force_on_random_simplices():
    rng = np.random.default_rng(5)
    for _ in range(4):
        V, th_hat, f, df = _simplex_problem(rng)
        for s in (1.0, -1.0):
            fv = f(V)
            fh = f(th_hat)[0]
            if s > 0:
                a0, w0 = lemma33(T64(fv)[None], T64([fh]), T64(th_hat)[None],
                                 T64(V), T64([s]))
                a0, w0 = a0.item(), w0[0].numpy()
            else:  # σ f concave: gradient law, a0 = 0
                a0, w0 = 0.0, df(th_hat)
            T = np.vstack([_simplex_samples(V), th_hat[None]])
            fT = f(T)

            def J(W, TT, s=s, fT=fT, fh=fh):
                return s * (fT[None, :] - fh + W @ (th_hat[None, :] - TT).T)

            g0 = df(th_hat)
            box = 4 * (np.abs(g0).max() + np.abs(fv).max() / np.ptp(V, 0).min()) + 1
            a_bf, _ = brute_force_minmax(J, T, -box * np.ones(2), box * np.ones(2), n_omega=41 ** 2)
            assert a0 >= -1e-12
            assert abs(a0 - a_bf) <= 1e-6 * (np.ptp(fv) + 1), (s, a0, a_bf)
            # ω0 attains it: max over the simplex of J(ω0, ·) equals a0
            assert J(w0[None], T).max() <= a0 + 1e-9 * (np.ptp(fv) + 1)


def test_lp_agrees_with_lemma31_on_grid_and_with_lemma33_on_vertices():
    # scalar: convex σf -> the maximiser is an end point; LP over the end points and a grid
    v, th_hat, sigma = _friction_cases(40, 6)
    a31, w31 = _lemma31_friction(v, th_hat, sigma)
    convex = torch.as_tensor(sigma * np.sign(v) > 0)
    grid = torch.linspace(TH_MIN, TH_MAX, 301, dtype=torch.float64)
    vt = torch.as_tensor(v)
    fg = torch.sign(vt)[:, None] * torch.exp(-grid[None, :] * vt[:, None] ** 2)
    fh = torch.sign(vt) * torch.exp(-torch.as_tensor(th_hat) * vt ** 2)
    a_lp, w_lp = minmax_lp(grid[:, None], fg, torch.as_tensor(th_hat)[:, None], fh, torch.as_tensor(sigma))
    span = (fg[:, -1] - fg[:, 0]).abs()
    assert ((a_lp - a31).abs()[convex] <= 1e-8 * span[convex]).all()
    assert torch.allclose(w_lp[convex, 0], w31[convex], rtol=1e-6, atol=0)
    # the vertex enumeration over the two end points gives the same
    ends = T64([[TH_MIN], [TH_MAX]])
    a_v, w_v = vertex_minmax(ends, fg[:, [0, -1]], torch.as_tensor(th_hat)[:, None], fh, torch.as_tensor(sigma))
    assert ((a_v - a31).abs()[convex] <= 1e-10 * span[convex]).all()
    # vector: simplex vertices, σf convex
    rng = np.random.default_rng(7)
    for _ in range(6):
        V, th, f, _ = _simplex_problem(rng)
        args = (T64(f(V))[None], T64(f(th)), T64(th)[None])
        a33, w33 = lemma33(args[0], args[1], args[2], T64(V), T64([1.0]))
        a_lp, w_lp = minmax_lp(T64(V), args[0], args[2], args[1], T64([1.0]))
        a_v, w_v = vertex_minmax(T64(V), args[0], args[2], args[1], T64([1.0]))
        assert abs(a_lp.item() - a33.item()) < 1e-8 and abs(a_v.item() - a33.item()) < 1e-10
        assert torch.allclose(w_lp, w33, atol=1e-7) and torch.allclose(w_v, w33, atol=1e-9)


def test_box_vertex_lp_equals_grid_lp_for_reactor_function_with_sigma_plus():
    """f = c θ1 exp(−θ2 s): σ = +1 maximum over a box sits at a corner (sheet §4.2)."""
    rng = np.random.default_rng(8)
    lo, hi = np.array([0.5, 1.0]), np.array([2.0, 3.0])
    corners = T64([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])
    a1 = np.linspace(lo[0], hi[0], 25)
    a2 = np.linspace(lo[1], hi[1], 25)
    G = T64(np.stack(np.meshgrid(a1, a2, indexing="ij"), -1).reshape(-1, 2))
    B = 6
    th_hat = T64(rng.uniform(lo, hi, (B, 2)))
    c = T64(rng.uniform(0.5, 2.0, B))
    sc = T64(rng.uniform(0.2, 1.5, B))

    def f(T):  # T (B, K, 2)
        return c[:, None] * T[..., 0] * torch.exp(-T[..., 1] * sc[:, None])

    fh = f(th_hat[:, None, :])[:, 0]
    sig = torch.ones(B, dtype=torch.float64)
    a_v, w_v = vertex_minmax(corners, f(corners.expand(B, -1, -1)), th_hat, fh, sig)
    Gg = torch.cat([G, corners], 0)
    a_g, w_g = minmax_lp(Gg, f(Gg.expand(B, -1, -1)), th_hat, fh, sig)
    assert torch.allclose(a_v, a_g, rtol=1e-7, atol=1e-12)
    # σ = −1: grid LP equals the grid vertex enumeration is too large; check against brute force
    for b in range(2):
        fT = f(Gg.expand(B, -1, -1))[b].numpy()

        def J(W, T, fT=fT, b=b):
            return -1.0 * (fT[None, :] - fh[b].item() + W @ (th_hat[b].numpy()[None, :] - T).T)

        a_bf, _ = brute_force_minmax(J, Gg.numpy(), -10 * np.ones(2), 10 * np.ones(2), n_omega=41 ** 2)
        a_lp, _ = minmax_lp(Gg, f(Gg.expand(B, -1, -1))[b:b + 1], th_hat[b:b + 1], fh[b:b + 1], -sig[b:b + 1])
        assert abs(a_lp.item() - a_bf) < 1e-6


def test_minmax_scalar_auto_detection_equals_declared_curvature():
    v, th_hat, sigma = _friction_cases(60, 9)
    vt, tht, st = (torch.as_tensor(a) for a in (v, th_hat, sigma))

    def f(phi, th):
        ph = phi if th.ndim == 1 else phi[:, None]
        return torch.sign(ph) * torch.exp(-th * ph ** 2)

    a_ref, w_ref = _lemma31_friction(v, th_hat, sigma)
    # declared per member: f convex for ẋ>0, concave for ẋ<0
    a_d, w_d = minmax_scalar(f, vt, tht, TH_MIN, TH_MAX, st, curvature=torch.sign(vt))
    a_a, w_a = minmax_scalar(f, vt, tht, TH_MIN, TH_MAX, st, curvature="auto", log_grid=True)
    assert torch.allclose(a_d, a_ref, rtol=1e-12, atol=0) and torch.allclose(w_d, w_ref, rtol=1e-9)
    assert torch.allclose(a_a, a_ref, rtol=1e-12, atol=0) and torch.allclose(w_a, w_ref, rtol=1e-9)
    curv = detect_curvature(torch.linspace(0, 1, 50, dtype=torch.float64),
                            torch.stack([torch.linspace(0, 1, 50) ** 2, -torch.linspace(0, 1, 50) ** 2,
                                         torch.sin(6 * torch.linspace(0, 1, 50))]).double())
    assert curv.tolist() == [1, -1, 0]


def test_dead_zone_error_is_zero_in_band_and_shifts_outside():
    e = T64([-3e-4, -1e-4, 0.0, 5e-5, 1e-4, 2.5e-4])
    ee = dead_zone_error(e, 1e-4)
    assert torch.allclose(ee, T64([-2e-4, 0, 0, 0, 0, 1.5e-4]), atol=1e-18)
