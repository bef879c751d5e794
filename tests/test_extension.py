"""The extension path: a network, a plant, a law term and an observer defined here, outside the
package, used by MRAC and by every law with no edit to neuroadapt (docs/extending.md walks through it)."""
import itertools
import json

import numpy as np
import pytest
import torch

import neuroadapt as na
from neuroadapt.approximators import Approximator
from neuroadapt.cli import main as cli_main
from neuroadapt.laws import LawTerm
from neuroadapt.observers import Observer
from neuroadapt.registry import lookup
from neuroadapt.sim import StateDecl

torch.set_default_dtype(torch.float64)


# ---------------------------------------------------------------------------- user code (as in docs/extending.md)
class ChebyshevNet(Approximator):
    """Tensor-product Chebyshev polynomials ``Π_j T_{k_j}(x_j / s_j)`` of total degree ≤ ``degree``."""

    def __init__(self, n_inputs: int = 2, degree: int = 3, scale=2.0):
        super().__init__()
        self.n_inputs = int(n_inputs)
        self.degree = int(degree)
        s = torch.as_tensor(scale, dtype=torch.float64).reshape(-1).expand(self.n_inputs).clone()
        self.register_buffer("scale", s)
        idx = [k for k in itertools.product(range(self.degree + 1), repeat=self.n_inputs) if sum(k) <= self.degree]
        self.register_buffer("index", torch.tensor(idx))  # (m, n) multi-indices
        self.n_features = len(idx)

    def features(self, x):
        s = (x / self.scale).clamp(-1.0, 1.0)
        T = [torch.ones_like(s), s]
        for _ in range(2, self.degree + 1):
            T.append(2 * s * T[-1] - T[-2])  # T_{k+1} = 2 s T_k − T_{k−1}
        T = torch.stack(T[: self.degree + 1], dim=2)  # (B, n, d+1)
        cols = [T[:, j, self.index[:, j]] for j in range(self.n_inputs)]  # each (B, m)
        phi = cols[0]
        for c in cols[1:]:
            phi = phi * c
        return phi


class RandomFourierNet(Approximator):
    """Random Fourier features ``√(2/m) cos(ωᵀx + b)`` (Rahimi & Recht 2007), fixed ω ~ N(0, 1/ℓ²), b ~ U(0, 2π)."""

    def __init__(self, n_inputs: int = 2, n_features: int = 40, lengthscale: float = 1.0, seed: int = 0):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        self.n_inputs, self.n_features = n_inputs, n_features
        self.register_buffer("omega", torch.randn(n_inputs, n_features, generator=g, dtype=torch.float64) / lengthscale)
        self.register_buffer("b", 2 * torch.pi * torch.rand(n_features, generator=g, dtype=torch.float64))

    def features(self, x):
        return (2.0 / self.n_features) ** 0.5 * torch.cos(x @ self.omega + self.b)


class Duffing(na.Plant):
    """User plant: x1' = x2, x2' = u + x1 − x1³ − 0.5 x2; the controller designs with the double integrator."""

    n_states = 2
    n_inputs = 1

    def f(self, t, x, u):
        x1, x2 = x[:, 0], x[:, 1]
        return torch.stack([x2, u[:, 0] + x1 - x1 ** 3 - 0.5 * x2], dim=1)

    def nominal_linear_model(self):
        return torch.tensor([[0.0, 1.0], [0.0, 0.0]]), torch.tensor([[0.0], [1.0]])


class LeakageToPrior(LawTerm):
    """User law term ``y = −σ (Θ − Θ₀)``: σ-modification towards a prior guess Θ₀ instead of zero."""

    def __init__(self, sigma: float, Theta0):
        self.sigma = float(sigma)
        self.Theta0 = torch.as_tensor(Theta0, dtype=torch.float64)

    def __call__(self, Theta, Phi, ctx):
        return -self.sigma * (Theta - self.Theta0)


class FilteredOutput(Observer):
    """User observer: x̂ is the output through a first-order low-pass, dx̂/dt = (y − x̂)/τ."""

    def __init__(self, tau: float = 0.01):
        super().__init__()
        self.tau = tau

    def bind(self, loop):
        self.n = loop.plant.n_states

    def state_decl(self):
        return {"xhat": StateDecl((self.n,))}

    def initial_state(self, batch, dtype, device):
        return {"xhat": torch.zeros(self.n, dtype=dtype, device=device)}

    def output(self, t, s, sig):
        return {"xhat": s["xhat"]}

    def derivative(self, t, s, sig):
        return {"xhat": (self._y(sig) - s["xhat"]) / self.tau}


# ---------------------------------------------------------------------------- the laws of neuroadapt.laws
LAWS = {
    "gradient": lambda G: na.AdaptiveLaw(G, [na.Gradient()]),
    "sigma": lambda G: na.AdaptiveLaw(G, [na.Gradient(), na.SigmaModification(0.01)]),
    "emod": lambda G: na.AdaptiveLaw(G, [na.Gradient(), na.EModification(0.05)]),
    "ocm": lambda G: na.AdaptiveLaw(G, [na.Gradient(), na.OptimalControlModification(0.2)]),
    "ocm_exact": lambda G: na.AdaptiveLaw(G, [na.Gradient(), na.OptimalControlModification(0.2, exact=True)]),
    "output_weighting": lambda G: na.AdaptiveLaw(G, [na.Gradient(), na.OutputWeighting(0.05)]),
    "norm_ball": lambda G: na.AdaptiveLaw(G, [na.Gradient()], projection=na.NormBallProjection(1.5)),
    "box": lambda G: na.AdaptiveLaw(G, [na.Gradient()], projection=na.BoxProjection(-1.0, 1.0)),
    "dead_zone": lambda G: na.AdaptiveLaw(G, [na.Gradient()], dead_zone=na.DeadZone(0.005, 0.005)),
    "user_term": lambda G: na.AdaptiveLaw(G, [na.Gradient(), LeakageToPrior(0.01, torch.zeros(10, 1))]),
}


def _loop(net, law, observer=None):
    return na.ClosedLoop(Duffing(x0=(1.0, 0.0)), na.MRAC(net, law), reference=na.Sine(1.0, 0.5),
                         ref_model=na.ReferenceModel.second_order(1.0, 0.707), observer=observer)


def test_chebyshev_features_are_cos_k_arccos():
    net = ChebyshevNet(2, 4, scale=2.0)
    x = 4 * torch.rand(30, 2, generator=torch.Generator().manual_seed(0)) - 2
    phi = net.features(x)
    th = torch.arccos(x / 2)
    ref = torch.stack([torch.cos(k[0] * th[:, 0]) * torch.cos(k[1] * th[:, 1]) for k in net.index.tolist()], 1)
    assert net.n_features == 15 and torch.allclose(phi, ref, atol=1e-12)


@pytest.mark.parametrize("law", sorted(LAWS))
def test_external_network_runs_in_mrac_with_every_law(law):
    """Member 0 has Γ ≈ 0 (the baseline controller), member 1 adapts: every law must cut the error."""
    net = ChebyshevNet(2, 3, scale=2.0)
    assert net.n_features == 10
    res = _loop(net, LAWS[law](torch.tensor([1e-9, 20.0]))).simulate(15.0, 0.02, batch=2, record=["ctrl.Theta"])
    m = res.metrics()
    assert not res.diverged.any()
    assert m["rms_error_final"][1] < 0.3 * m["rms_error_final"][0], m["rms_error_final"]
    if law in ("norm_ball", "box"):  # the bounds are tighter than the unconstrained weights (‖Θ‖ 2.3, max 1.35)
        Th = torch.as_tensor(res.trajectory["ctrl.Theta"][:, 1])
        proj = LAWS[law](1.0).projection
        assert bool(proj.contains(Th, tol=1e-9).all())
        size = torch.linalg.vector_norm(Th[:, :, 0], dim=1).max() if law == "norm_ball" else Th.abs().max()
        assert size > 0.98 * (1.5 if law == "norm_ball" else 1.0)  # the projection was active


def test_user_law_term_adds_to_the_builtin_terms_as_its_formula():
    law = LAWS["user_term"](3.0)
    P, B = torch.tensor([[1.5, 0.5], [0.5, 1.0]]), torch.tensor([[0.0], [1.0]])
    law.bind({"P": P, "B": B}, {"e"}, 10, 1)
    g = torch.Generator().manual_seed(1)
    Theta, Phi, e = (torch.randn(*s, generator=g, dtype=torch.float64) for s in ((4, 10, 1), (4, 10), (4, 2)))
    ref = 3.0 * (Phi.unsqueeze(2) * (e @ P @ B).unsqueeze(1) - 0.01 * Theta)
    assert torch.allclose(law.rate(Theta, Phi, {"e": e}), ref, atol=1e-14)


def test_random_fourier_network_and_user_observer_run_in_mrac_unchanged():
    net = RandomFourierNet(2, 60, lengthscale=1.0, seed=3)
    res = _loop(net, LAWS["sigma"](torch.tensor([1e-9, 20.0])), observer=FilteredOutput(0.01)).simulate(
        15.0, 0.02, batch=2, record_every=5)
    m = res.metrics()
    assert m["rms_error_final"][1] < 0.3 * m["rms_error_final"][0], m["rms_error_final"]
    tr = res.trajectory
    assert np.allclose(tr["e"], tr["obs.xhat"] - tr["ref.x_m"], atol=1e-14)  # MRAC read the user's x̂


def test_external_blocks_by_import_path_through_neuroadapt_run(tmp_path):
    assert lookup("network", "test_extension:ChebyshevNet") is ChebyshevNet
    cfg = tmp_path / "cheb.yaml"
    cfg.write_text(
        "name: duffing_chebyshev\n"
        "plant: {type: 'test_extension:Duffing', x0: [1.0, 0.0]}\n"
        "network: {type: 'test_extension:ChebyshevNet', n_inputs: 2, degree: 3, scale: 2.0}\n"
        "law:\n  Gamma: [1.0e-9, 20.0]\n  terms: [{type: gradient}, {type: sigma, sigma: 0.01}]\n"
        "controller: {type: mrac}\n"
        "reference: {type: sine, amplitude: 1.0, omega: 0.5}\n"
        "ref_model: {type: second_order, omega_n: 1.0, zeta: 0.707}\n"
        "sim: {T: 15.0, dt: 0.02}\n")
    out = tmp_path / "run"
    assert cli_main(["run", str(cfg), "--out", str(out), "--no-figures", "--no-progress"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    final = metrics["rms_error_final"] if "rms_error_final" in metrics else metrics["metrics"]["rms_error_final"]
    assert final[1] < 0.3 * final[0]
