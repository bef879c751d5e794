"""Direct adaptive fuzzy/neural control of square MIMO plants (Ordóñez & Passino 2001, §11.2).

Implementation of ordonez_passino_mimo_fuzzy.md §2.2–2.4 (the control and update laws are
*reconstructed* there from a Lyapunov argument; the seed text stops before them).

Plant class (eqs. 11.1–11.3): ``Y^{(r)} = A(X, t) + B(X, t) U`` with vector relative degree
``r = (r_1, …, r_p)``, the state ``X`` measured.  The controller needs, per output ``i``, the state
entries holding ``y_i, …, y_i^{(r_i−1)}`` (``plant.output_states``) and the reference derivatives
``r_i, …, r_i^{(r_i)}`` (a command with ``derivatives(t, k)``, e.g.
:class:`~neuroadapt.reference.analytic.AnalyticSines`).  It never reads ``A`` or ``B``.

Sign convention (mapped from the sheet, which writes ``e = r − y``)
-------------------------------------------------------------------
neuroadapt's tracking error is ``e = y − r`` (plant minus reference), the sheet's ``−e``; every
filtered quantity flips with it.  With ``L_i(s) = s^{r_i−1} + k_{i,r_i−2} s^{r_i−2} + … + k_{i,0}``
Hurwitz (default ``(s + λ)^{r_i−1}``):

* filtered error (§2.2) ``s_i = e_i^{(r_i−1)} + Σ_k k_{i,k} e_i^{(k)}`` (signal ``e_s``, the sheet's ``−e_{s_i}``);
* ``ē_i = Σ_k k_{i,k} e_i^{(k+1)}`` (``ṡ_i − e_i^{(r_i)}``, no ``e^{(r_i)}`` in it);
* linearised input ``ν_i = r_i^{(r_i)} − η s_i − ē_i`` (the sheet's ``r^{(r)} + η e_s + ē_s``);
* exact error equation ``Ṡ = −η S + B(X)(U − U*)``, ``U* = B⁻¹(−A + ν)`` (eq. 11.4).

Control (§2.3), framework signs (adaptive signals enter with a minus)::

    U = U_k(X, ν) − Θᵀ ζ(X, ν) + U_s,      U_s = −D ∘ sat(S / ε) − ½ b_d(X) S
    dΘ/dt = Q ζ Sᵀ                          (Θ (m, p): column i is −θ_i of the sheet)

which is the sheet's ``U = U_k + Û + U_s``, ``u_s_i = D_i sgn(e_s_i) + ½ b_d e_s_i``,
``θ̇_i = Q_i ζ_i e_s_i`` with ``θ_i = −Θ[:, i]`` and ``e_s = −S``.  The update law is an
:class:`~neuroadapt.laws.AdaptiveLaw` with the :class:`~neuroadapt.laws.terms.Gradient` term
and the context ``e = S``, ``P = B = I_p`` (so σ-modification, projection or a dead zone
compose if wanted; the default is the pure gradient law of the sheet).

Lyapunov argument (§2.5), in these signs: with ``Θ̃ = Θ − Θ*``, ``U* − U_k = −Θ*ᵀζ + d``,
``|d_i| ≤ D_i``::

    V = ½ Sᵀ B⁻¹ S + ½ tr(Θ̃ᵀ Q⁻¹ Θ̃)
    V̇ = −η Sᵀ B⁻¹ S − Sᵀ(U_s' + d) + ½ Sᵀ (d/dt B⁻¹) S ≤ −(η / σ_max) ‖S‖²    (sgn smoothing)

where ``U_s' = D ∘ sgn(S) + ½ b_d S``; the ``Θ̃`` terms cancel under ``dΘ/dt = QζSᵀ``.  With
``sat(S/ε)`` the bound holds outside the boundary layer ``|S_i| ≤ ε``: tracking to ``O(ε)``.

Assumption P3 (reconstructed, medium-low confidence; sheet §1)
---------------------------------------------------------------
The direct scheme needs, on the compact set ``S_x`` of allowed states,

* ``B(X, t)`` **symmetric positive definite** (so ``V`` above is a Lyapunov function and
  ``λ_min(B⁻¹) = 1/σ_max``, ``λ_max(B⁻¹) = 1/σ_min`` by P1, eqs. 11.5–11.6);
* a known ``b_d(X) ≥ ‖d/dt B⁻¹(X, t)‖₂`` along solutions (``plant.b_d`` or a callable).

SISO (Spooner & Passino 1996): ``0 < β0 ≤ β(x) ≤ β1``, ``|β̇| ≤ B_β(x)``, so ``b_d = B_β/β0²``;
see :func:`spooner_passino`, which is this class at ``p = 1``.  :func:`check_p3` tests the
symmetric-PD part on sample states for a plant that exposes ``io_model``.

Also P4: ``|u_i* − θ_i*ᵀζ| ≤ D_i`` on the region of interest (``D`` here).
"""
from __future__ import annotations

import math
from typing import Callable, Optional, Sequence, Union

import torch

from .._validate import as_tensor, nonneg, positive
from ..approximators.base import Approximator
from ..errors import BuildError, ConfigError
from ..laws.base import AdaptiveLaw
from ..laws.terms import Gradient
from ..registry import register
from ..sim.block import StateDecl
from .base import Controller

Tensor = torch.Tensor

SMOOTHING = ("sat", "sign", "tanh")


# ---------------------------------------------------------------------------- helpers
def hurwitz_filter(r: int, lam: float) -> list:
    """Coefficients ``[k_0, …, k_{r−2}]`` of ``L(s) = (s + λ)^{r−1}`` (leading 1 omitted)."""
    n = int(r) - 1
    return [math.comb(n, k) * lam ** (n - k) for k in range(n)]


def smooth_sign(S: Tensor, epsilon: float, kind: str) -> Tensor:
    """``sgn(S)`` or its smoothing: ``sat(S/ε)`` (default) or ``tanh(S/ε)``."""
    if kind == "sign":
        return torch.sign(S)
    if kind == "tanh":
        return torch.tanh(S / epsilon)
    return (S / epsilon).clamp(-1.0, 1.0)


def check_p3(plant, X: Tensor, tol: float = 0.0) -> float:
    """Check the symmetric-positive-definite part of assumption P3 on sample states.

    Parameters
    ----------
    plant : object with ``io_model(X) -> (A (B, p), B (B, p, p))``
    X : (N, n)
        Sample states (in ``S_x``).

    Returns
    -------
    float
        Smallest eigenvalue of ``B(X)`` over the samples.  Raises :class:`BuildError` when ``B``
        is not symmetric (relative 1e-10) or not positive definite.
    """
    _, Bm = plant.io_model(X)
    asym = (Bm - Bm.transpose(-1, -2)).abs().amax().item()
    scale = max(1.0, Bm.abs().amax().item())
    if asym > 1e-10 * scale:
        raise BuildError(f"assumption P3: B(X) of {type(plant).__name__} is not symmetric "
                         f"(max |B − Bᵀ| = {asym:.3g}); the direct scheme's Lyapunov function needs it")
    lam = torch.linalg.eigvalsh(0.5 * (Bm + Bm.transpose(-1, -2))).amin().item()
    if lam <= tol:
        raise BuildError(f"assumption P3: B(X) of {type(plant).__name__} is not positive definite "
                         f"(smallest eigenvalue {lam:.3g})")
    return lam


def _mask(value, field: str) -> Tensor:
    """A bool or per-member (B,) switch as a float tensor ``(1|B,)``."""
    v = torch.as_tensor(value, dtype=torch.float64).reshape(-1)
    if not bool(((v == 0) | (v == 1)).all()):
        raise ConfigError(field, f"expected True/False or one 0/1 per batch member, got {v.tolist()}")
    return v


# ---------------------------------------------------------------------------- networks
@register("network", "product_features")
class ProductFeatures(Approximator):
    """``ζ(w) = φ(w[inputs]) ⊗ [1, z(w)]`` for any basis ``φ`` (RBF, MLP hidden layer, fuzzy basis).

    The Takagi–Sugeno structure of sheet §2.1 with the normalised fuzzy memberships replaced by
    another basis: the "class of neural networks" the chapter allows in place of the T–S system.
    Linear in its weights, so the update law and its proof are unchanged.

    Parameters
    ----------
    basis : Approximator
        Features ``φ`` of the selected inputs, ``(B, k) -> (B, M)``.
    inputs : sequence of int
        Entries of ``w`` fed to ``basis`` (``len(inputs) == basis.n_inputs``).
    z : callable
        Consequent regressors ``(B, n_inputs) -> (B, n_z)``.
    n_z : int
    n_inputs : int
        Size of ``w``.
    """

    def __init__(self, basis: Approximator, inputs: Sequence[int], z: Callable[[Tensor], Tensor], n_z: int,
                 n_inputs: int):
        super().__init__()
        if not isinstance(basis, Approximator):
            raise ConfigError("network.basis", f"expected an Approximator, got {type(basis).__name__}")
        self.basis = basis
        self.inputs = [int(i) for i in inputs]
        if len(self.inputs) != basis.n_inputs:
            raise ConfigError("network.inputs", f"{len(self.inputs)} indices for a basis of {basis.n_inputs} inputs")
        self.z_fn = z
        self.n_z = int(n_z)
        self.n_inputs = int(n_inputs)
        self.n_features = basis.n_features * (self.n_z + 1)

    def features(self, w: Tensor) -> Tensor:
        phi = self.basis.features(w[:, self.inputs])
        zb = torch.cat([torch.ones_like(w[:, :1]), self.z_fn(w)], dim=1)
        return (phi.unsqueeze(2) * zb.unsqueeze(1)).reshape(w.shape[0], -1)


# ---------------------------------------------------------------------------- controller
@register("controller", "direct_adaptive_fuzzy")
class DirectAdaptiveFuzzy(Controller):
    """Direct adaptive fuzzy/neural controller for square MIMO plants (sheet §2.3; see the module docstring).

    Parameters
    ----------
    network : Approximator
        Adaptive element; its input is ``w = [X, ν]`` (``n + p`` entries) and ``ζ = network.features(w)``
        (``(B, m)``), one regressor shared by every channel (sheet §2.7).  A
        :class:`~neuroadapt.approximators.TakagiSugeno` with premises on some state entries and
        consequents in ``(X, ν)`` is the sheet's default.
    Q : float, (B,) or (m, m)
        Adaptation gain ``Q = Qᵀ > 0`` (per-member scalars allowed: one batched run sweeps Q).
        Ignored when ``law`` is given.
    D : float or (p,)
        Representation-error bound ``D_i`` of P4 (units of ``u``), ``≥ 0``.
    epsilon : float
        Boundary-layer width ``ε`` of ``sat(S/ε)`` (units of ``S``).
    lam : float
        ``λ > 0`` of the default filters ``L_i(s) = (s + λ)^{r_i−1}``.
    eta : float or (B,)
        ``η > 0`` of the error equation ``Ṡ = −ηS + B(U − U*)`` (common to every channel, sheet §2.2).
    b_d : "plant", callable, float or None
        Known bound ``b_d(X) ≥ ‖d/dt B⁻¹‖`` of P3: ``"plant"`` reads ``plant.b_d(X)``; a callable
        ``(B, n) -> (B,)``; a constant; ``None`` for 0.
    smoothing : {"sat", "sign", "tanh"}
    filter_coeffs : sequence of sequences, optional
        Explicit ``[k_{i,0}, …, k_{i,r_i−2}]`` per channel (overrides ``lam``).
    U_k : callable, optional
        Known part of the control ``(X (B, n), ν (B, p)) -> (B, p)`` (sheet §2.3); the network then
        learns ``U* − U_k``.
    law : AdaptiveLaw, optional
        Update law on ``(Θ, ζ, {"e": S})``; default ``AdaptiveLaw(Q, [Gradient()])``.
    Theta0 : (m, p) or (B, m, p), optional
        Initial weights (zeros). Prior linguistic knowledge enters here, with the sign flip above.
    use_Us, learn : bool or (B,) of 0/1
        Per-member switches of the bounding term and of adaptation (ablations as one batched run).
    relative_degree, output_states : optional
        Override the plant's attributes.
    check_assumptions : bool
        At build, check P3's symmetric-PD ``B`` at the initial state when the plant has ``io_model``.

    Signals written: ``u``, ``e`` (``y − r``, (B, p)), ``e_s`` (``S``), ``nu``, ``u_hat`` (``Θᵀζ``),
    ``u_s``, ``zeta``.  State: ``Theta`` (B, m, p).
    """

    def __init__(self, network: Approximator, Q=20.0, D=0.2, epsilon: float = 0.02, lam: float = 2.0,
                 eta=2.0, b_d: Union[str, Callable, float, None] = "plant", smoothing: str = "sat",
                 filter_coeffs: Optional[Sequence[Sequence[float]]] = None, U_k: Optional[Callable] = None,
                 law: Optional[AdaptiveLaw] = None, Theta0=None, use_Us=True, learn=True,
                 relative_degree: Optional[Sequence[int]] = None,
                 output_states: Optional[Sequence[Sequence[int]]] = None, check_assumptions: bool = True):
        super().__init__()
        if not isinstance(network, Approximator):
            raise ConfigError("controller.network", f"expected an Approximator, got {type(network).__name__}")
        self.network = network
        if smoothing not in SMOOTHING:
            raise ConfigError("controller.smoothing", f"must be one of {SMOOTHING}, got {smoothing!r}")
        self.smoothing = smoothing
        self.epsilon = positive(epsilon, "controller.epsilon")
        self.lam = positive(lam, "controller.lam")
        eta_t = as_tensor(eta, "controller.eta").reshape(-1)
        if (eta_t <= 0).any():
            raise ConfigError("controller.eta", f"must be > 0, got {eta_t.tolist()}")
        self.register_buffer("eta", eta_t.reshape(-1, 1))
        D_t = as_tensor(D, "controller.D").reshape(-1)
        if (D_t < 0).any():
            raise ConfigError("controller.D", f"must be >= 0, got {D_t.tolist()}")
        self.register_buffer("D", D_t.reshape(1, -1))
        if isinstance(b_d, str) and b_d != "plant":
            raise ConfigError("controller.b_d", f"expected 'plant', a callable, a number or None, got {b_d!r}")
        if not (b_d is None or callable(b_d) or isinstance(b_d, str)):
            b_d = nonneg(b_d, "controller.b_d")
        self._b_d_spec = b_d
        self.U_k = U_k
        self._filter_coeffs = filter_coeffs
        if law is None:
            law = AdaptiveLaw(Q, [Gradient()])
        if not isinstance(law, AdaptiveLaw):
            raise ConfigError("controller.law", f"expected an AdaptiveLaw, got {type(law).__name__}")
        self.law = law
        self._Theta0 = None if Theta0 is None else as_tensor(Theta0, "controller.Theta0")
        self.register_buffer("use_Us", _mask(use_Us, "controller.use_Us"))
        self.register_buffer("learn", _mask(learn, "controller.learn"))
        self._all_Us = bool((self.use_Us == 1).all())
        self._all_learn = bool((self.learn == 1).all())
        self._rd = None if relative_degree is None else [int(v) for v in relative_degree]
        self._os = None if output_states is None else [[int(j) for j in ch] for ch in output_states]
        self.check_assumptions = bool(check_assumptions)

    # ------------------------------------------------------------------ build
    def bind(self, loop):
        plant = loop.plant
        rd = self._rd if self._rd is not None else getattr(plant, "relative_degree", None)
        os_ = self._os if self._os is not None else getattr(plant, "output_states", None)
        if not rd or not os_:
            raise BuildError(f"controller (direct adaptive fuzzy) needs the plant's relative_degree and "
                             f"output_states (the state entries of y_i, ..., y_i^(r_i - 1)); "
                             f"{type(plant).__name__} declares neither: pass them to the controller")
        if len(rd) != len(os_) or any(len(ch) != r for ch, r in zip(os_, rd)):
            raise BuildError(f"controller.output_states {os_} do not match relative_degree {rd}")
        p = len(rd)
        n = plant.n_states
        if plant.n_inputs != p:
            raise BuildError(f"controller (direct adaptive fuzzy) needs a square plant: {plant.n_inputs} inputs, "
                             f"{p} outputs")
        if any(j < 0 or j >= n for ch in os_ for j in ch):
            raise BuildError(f"controller.output_states {os_} index outside the {n} plant states")
        self.relative_degree, self.output_states, self.p, self.n = list(rd), [list(c) for c in os_], p, n
        if self._filter_coeffs is not None:
            fc = [[float(v) for v in c] for c in self._filter_coeffs]
            if len(fc) != p or any(len(c) != r - 1 for c, r in zip(fc, rd)):
                raise ConfigError("controller.filter_coeffs", f"expected {p} lists of r_i - 1 = "
                                                              f"{[r - 1 for r in rd]} coefficients, got {fc}")
            for i, c in enumerate(fc):
                if c:
                    roots = torch.from_numpy(__import__("numpy").roots([1.0] + c[::-1]))
                    if (roots.real >= 0).any():
                        raise ConfigError("controller.filter_coeffs", f"L_{i}(s) with {c} is not Hurwitz")
        else:
            fc = [hurwitz_filter(r, self.lam) for r in rd]
        self.filter_coeffs = fc
        ref = loop.reference
        if ref is None or not hasattr(ref, "derivatives"):
            raise BuildError("controller (direct adaptive fuzzy) needs a reference command with analytic "
                             "derivatives(t, order) (e.g. reference type 'analytic_sines')")
        self._ref = ref
        if self.network.n_inputs != n + p:
            raise ConfigError("controller.network", f"network input size {self.network.n_inputs} != n + p = {n + p} "
                                                    f"(its input is [X, nu])")
        if self.D.shape[1] not in (1, p):
            raise ConfigError("controller.D", f"expected a scalar or {p} values, got {self.D.reshape(-1).tolist()}")
        spec = self._b_d_spec
        if spec == "plant":
            if not hasattr(plant, "b_d"):
                raise BuildError(f"controller.b_d = 'plant' but {type(plant).__name__} has no b_d(X); "
                                 f"give b_d (callable, number or None)")
            self._b_d_fn = plant.b_d
        elif callable(spec):
            self._b_d_fn = spec
        else:
            c = 0.0 if spec is None else float(spec)
            self._b_d_fn = lambda x, c=c: torch.full((x.shape[0],), c, dtype=x.dtype, device=x.device)
        if self.check_assumptions and hasattr(plant, "io_model"):
            check_p3(plant, plant.x0.reshape(-1, n).to(torch.float64))
        m = self.network.n_features
        eye = torch.eye(p, dtype=torch.float64)
        self.law.bind({"P": eye, "B": eye}, {"e"}, m, p, owner="DirectAdaptiveFuzzy")
        th0 = torch.zeros(m, p, dtype=torch.float64) if self._Theta0 is None else self._Theta0
        if tuple(th0.shape[-2:]) != (m, p):
            raise ConfigError("controller.Theta0", f"expected shape {(m, p)} (features, outputs), got "
                                                   f"{tuple(th0.shape)}")
        self.register_buffer("Theta0", th0)
        self.r_max = max(rd)
        # index and weight tables of tracking_signals: S_i = Σ_k Kc[i, k] e_i^{(k)}, ē_i = Σ_k Kb[i, k] e_i^{(k)}
        idx = torch.zeros(p, self.r_max, dtype=torch.long)
        Kc = torch.zeros(p, self.r_max, dtype=torch.float64)
        Kb = torch.zeros(p, self.r_max, dtype=torch.float64)
        for i, (ch, r, c) in enumerate(zip(self.output_states, rd, fc)):
            idx[i, :r] = torch.as_tensor(ch)
            Kc[i, r - 1] = 1.0
            for k, ck in enumerate(c):
                Kc[i, k] += ck
                Kb[i, k + 1] += ck
        self._idx, self._Kc, self._Kb = idx, Kc, Kb
        self._top = torch.as_tensor(rd, dtype=torch.long)
        self._ar = torch.arange(p)

    def state_decl(self):
        return {"Theta": StateDecl(tuple(self.Theta0.shape[-2:]))}

    def initial_state(self, batch, dtype, device):
        for name in ("use_Us", "learn", "eta"):
            n = getattr(self, name).shape[0]
            if n not in (1, batch):
                raise ConfigError(f"controller.{name}", f"has {n} per-member values but the run has {batch} members")
        return {"Theta": self.Theta0.to(dtype=dtype, device=device)}

    # ------------------------------------------------------------------ laws
    def tracking_signals(self, x: Tensor, rd: Tensor) -> dict:
        """Errors, filtered error and linearised input of sheet §2.2 (framework signs).

        Parameters
        ----------
        x : (B, n)
            Plant state.
        rd : (1|B, p, r_max + 1)
            Reference derivatives ``r_i^{(k)}``.

        Returns
        -------
        dict with ``e`` (B, p) ``= y − r``, ``e_s`` (B, p) ``= S``, ``nu`` (B, p), ``ebar`` (B, p).
        """
        idx, Kc, Kb, top_i = self._idx, self._Kc.to(x.dtype), self._Kb.to(x.dtype), self._top
        r_max = idx.shape[1]
        E = x[:, idx] - rd[:, :, :r_max]  # e_i^{(k)} (B, p, r_max); padded entries carry zero weight
        S = (E * Kc).sum(-1)
        eb = (E * Kb).sum(-1)
        top = rd[:, self._ar, top_i].expand_as(S)
        nu = top - self.eta.to(x.dtype) * S - eb
        return {"e": E[..., 0], "e_s": S, "nu": nu, "ebar": eb}

    def bounding_term(self, x: Tensor, S: Tensor) -> Tensor:
        """``U_s = −D ∘ sat(S/ε) − ½ b_d(X) S`` (sheet §2.3, framework signs): ``(B, p)``."""
        bd = self._b_d_fn(x).reshape(-1, 1).to(S.dtype)
        return -(self.D.to(S.dtype) * smooth_sign(S, self.epsilon, self.smoothing) + 0.5 * bd * S)

    def output(self, t, s, sig):
        x = self.measurement(sig)
        rd = self._ref.derivatives(t, self.r_max).to(x.dtype)
        ts = self.tracking_signals(x, rd)
        w = torch.cat([x, ts["nu"]], dim=1)
        zeta = self.network.features(w)
        Theta = s["Theta"]
        u_hat = torch.bmm(zeta.unsqueeze(1), Theta.expand(zeta.shape[0], -1, -1)).squeeze(1)
        u_s = self.bounding_term(x, ts["e_s"])
        if not self._all_Us:
            u_s = self.use_Us.to(x.dtype).reshape(-1, 1) * u_s
        u = u_s - u_hat
        if self.U_k is not None:
            u = u + self.U_k(x, ts["nu"])
        return {"u": u, "e": ts["e"], "e_s": ts["e_s"], "nu": ts["nu"], "u_hat": u_hat, "u_s": u_s, "zeta": zeta}

    def theta_rate(self, Theta: Tensor, zeta: Tensor, S: Tensor) -> Tensor:
        """``dΘ/dt = Q ζ Sᵀ`` (times the per-member learning switch): ``(B, m, p)``."""
        r = self.law.rate(Theta, zeta, {"e": S})
        if self._all_learn:
            return r
        return self.learn.to(r.dtype).reshape(-1, 1, 1) * r

    def derivative(self, t, s, sig):
        return {"Theta": self.theta_rate(s["Theta"], sig["zeta"], sig["e_s"])}


@register("controller", "spooner_passino")
def spooner_passino(network: Approximator, Q=20.0, D=0.2, epsilon: float = 0.02, lam: float = 2.0, eta=2.0,
                    beta0: Optional[float] = None, B_beta: Optional[Callable] = None, smoothing: str = "sat",
                    **kwargs) -> DirectAdaptiveFuzzy:
    """SISO direct adaptive controller of Spooner & Passino (1996) (sheet §2.4) as ``p = 1`` of the MIMO code.

    ``u = θᵀζ(x, ν) + D sgn(e_s) + B_β(x)/(2β0²) e_s``, ``θ̇ = Q ζ e_s`` in the sheet's ``e = r − y``;
    here ``b_d = B_β/β0²`` and the framework signs of :class:`DirectAdaptiveFuzzy`.  Without
    ``beta0``/``B_beta`` the plant's ``b_d`` is used.
    """
    if (beta0 is None) != (B_beta is None):
        raise ConfigError("controller.beta0", "give both beta0 and B_beta, or neither (then plant.b_d is used)")
    if beta0 is not None:
        b0 = positive(beta0, "controller.beta0")
        b_d = lambda x: B_beta(x) / b0 ** 2  # noqa: E731
    else:
        b_d = "plant"
    return DirectAdaptiveFuzzy(network, Q=Q, D=D, epsilon=epsilon, lam=lam, eta=eta, b_d=b_d, smoothing=smoothing,
                               **kwargs)


@register("controller", "feedback_linearization")
class FeedbackLinearization(Controller):
    """Exact feedback linearisation ``U = B⁻¹(−A + ν)`` with the plant's true ``io_model`` (benchmark, claim S4).

    ``ν`` is the linearised input of sheet §2.2 with the same ``λ``, ``η`` as the adaptive controller.
    Writes ``u``, ``e`` (``y − r``), ``e_s``, ``nu``.
    """

    def __init__(self, lam: float = 2.0, eta: float = 2.0):
        super().__init__()
        self._inner_args = dict(lam=lam, eta=eta)

    def bind(self, loop):
        plant = loop.plant
        if not hasattr(plant, "io_model"):
            raise BuildError(f"feedback_linearization needs plant.io_model; {type(plant).__name__} has none")
        self._plant = plant
        helper = DirectAdaptiveFuzzy(_NullNet(plant.n_states + plant.n_inputs), b_d=None, check_assumptions=False,
                                     **self._inner_args)
        helper.bind(loop)
        self._helper = helper

    def output(self, t, s, sig):
        x = self.measurement(sig)
        rd = self._helper._ref.derivatives(t, self._helper.r_max).to(x.dtype)
        ts = self._helper.tracking_signals(x, rd)
        u = self._plant.ideal_control(x, ts["nu"])
        return {"u": u, "e": ts["e"], "e_s": ts["e_s"], "nu": ts["nu"]}


class _NullNet(Approximator):
    """One constant feature (used only to reuse the tracking-signal code)."""

    def __init__(self, n_inputs: int):
        super().__init__()
        self.n_inputs = int(n_inputs)
        self.n_features = 1

    def features(self, x):
        return torch.ones_like(x[:, :1])
