"""MRAC whose adaptive element is a multilayer network adapted in all layers.

:class:`~neuroadapt.controllers.MRAC` covers networks linear in their adapted weights
(including an :class:`~neuroadapt.approximators.MLP` adapted in its outer layer only).
:class:`NNMRAC` adapts every layer with the Lewis–Yesildirek–Liu laws of
:class:`~neuroadapt.laws.two_layer.TwoLayerLaw`.  It reuses MRAC's design (model matching
gains, Lyapunov ``P``) and adds the hidden-layer weights as loop states.
"""
from __future__ import annotations

from typing import Optional, Sequence

import torch

from .._validate import as_tensor
from ..approximators.mlp import MLP
from ..errors import BuildError, ConfigError
from ..laws.two_layer import TwoLayerLaw
from ..registry import register
from ..sim.block import StateDecl
from .base import Controller
from .linear import model_matching

_CACHE_KEY = "_nn_mrac_cache"


@register("controller", "nn_mrac")
class NNMRAC(Controller):
    """``u = −K_x x + K_r r − Ŵᵀ σ̄(V̂ᵀ ζ̄)``, ``W`` and ``V`` adapted by :class:`TwoLayerLaw`.

    For ``dx/dt = A x + B (u + Δ)`` and the reference model ``dx_m/dt = A_m x_m + B_m r`` with
    ``A − B K_x = A_m``, ``B K_r = B_m``, the error is ``de/dt = A_m e − B (u_ad − Δ)``
    (Nguyen 2008 eqs. 8–9), ``P`` solves ``A_mᵀP + PA_m = −Q`` and the law is driven by
    ``ρ = BᵀPe`` (Lewis, Yesildirek & Liu 1996; hoseini_farrokhi eq. 24 with ρ the MRAC signal).

    Parameters
    ----------
    network : MLP
        One or two hidden layers; its ``V0`` are the initial hidden weights.
    law : TwoLayerLaw, optional
        The tuning laws; when omitted they are built from ``Gamma_W``, ``Gamma_V``, ``Gamma_V2``,
        ``sigma_W``, ``sigma_V``, ``mu_W``, ``mu_V`` (the :class:`TwoLayerLaw` parameters), which is
        how a config gives them (``controller: {type: nn_mrac, Gamma_W: 10, Gamma_V: 5, ...}``).
    Q : (n, n), optional
        Lyapunov weight (identity).
    K_x : (p, n), K_r : (p, r), optional
        Baseline gains; by model matching from the plant's nominal ``(A, B)`` when omitted.
    W0 : (m, p) or (B, m, p), optional
        Initial outer weights (zeros).
    V0 : sequence of (a_l, h_l) or (B, a_l, h_l), optional
        Initial hidden weights (the network's ``V0``); per member allowed.
    input_signal : str, optional
        Signal fed to the network instead of the measured state (for example ``"zeta"`` from a
        :class:`~neuroadapt.observers.TappedDelayLine`); its width must be ``network.n_inputs``.

    States: ``W`` and ``V`` (one hidden layer) or ``V1``, ``V2`` (two).
    Signals written: ``u``, ``e``, ``u_ad``, ``phi``, ``rho``.
    """

    def __init__(self, network: MLP, law: Optional[TwoLayerLaw] = None, Q=None, K_x=None, K_r=None, W0=None,
                 V0: Optional[Sequence] = None, input_signal: Optional[str] = None, Gamma_W=None, Gamma_V=None,
                 Gamma_V2=None, sigma_W=0.0, sigma_V=None, mu_W=0.0, mu_V=None):
        super().__init__()
        if law is None:
            if Gamma_W is None or Gamma_V is None:
                raise ConfigError("controller.Gamma_W", "give a TwoLayerLaw as 'law', or the gains Gamma_W and Gamma_V")
            law = TwoLayerLaw(Gamma_W, Gamma_V, sigma_W=sigma_W, sigma_V=sigma_V, mu_W=mu_W, mu_V=mu_V,
                              Gamma_V2=Gamma_V2)
        elif Gamma_W is not None or Gamma_V is not None:
            raise ConfigError("controller.Gamma_W", "give either 'law' or the gains, not both")
        if not isinstance(network, MLP):
            raise ConfigError("network", f"NNMRAC adapts an MLP in all layers, got {type(network).__name__} "
                                         f"(use MRAC for networks linear in their weights)")
        if not isinstance(law, TwoLayerLaw):
            raise ConfigError("law", f"expected a TwoLayerLaw, got {type(law).__name__}")
        self.network = network
        self.law = law
        self._Q = None if Q is None else as_tensor(Q, "controller.Q", ndim=2)
        self._K_x = None if K_x is None else as_tensor(K_x, "controller.K_x")
        self._K_r = None if K_r is None else as_tensor(K_r, "controller.K_r")
        self._W0 = None if W0 is None else as_tensor(W0, "controller.W0")
        self._V0 = None if V0 is None else [as_tensor(v, f"controller.V0[{i}]") for i, v in enumerate(V0)]
        self.input_signal = input_signal
        self.layer_names = network.layer_names()

    def bind(self, loop):
        mm = model_matching(loop, "NNMRAC", self._K_x, self._K_r, self._Q)
        n, p = mm.B.shape
        if self.input_signal is None and self.network.n_inputs != n:
            raise ConfigError("network", f"network input size {self.network.n_inputs} != plant state size {n}; "
                                         f"set input_signal to feed another signal")
        for name in ("K_x", "K_r", "P", "B", "Q"):
            self.register_buffer(name, getattr(mm, name))
        self.register_buffer("A_c", mm.A_m)
        m = self.network.n_features
        shapes = self.network.layer_shapes()
        self.law.bind(mm.law_constants, {"e", "x", "x_m", "r"}, shapes, m, p, owner="NNMRAC")
        W0 = torch.zeros(m, p, dtype=torch.float64) if self._W0 is None else self._W0
        if tuple(W0.shape[-2:]) != (m, p):
            raise ConfigError("controller.W0", f"expected shape {(m, p)} (features, inputs), got {tuple(W0.shape)}")
        V0 = self.network.V0 if self._V0 is None else self._V0
        if len(V0) != len(shapes):
            raise ConfigError("controller.V0", f"expected {len(shapes)} hidden weight matrices, got {len(V0)}")
        for i, (v, sh) in enumerate(zip(V0, shapes)):
            if tuple(v.shape[-2:]) != sh:
                raise ConfigError(f"controller.V0[{i}]", f"expected shape {sh}, got {tuple(v.shape)}")
        self.register_buffer("W0", W0)
        self._V0_init = [v.clone() for v in V0]
        self.n_out = p

    # ------------------------------------------------------------------ state
    def state_decl(self):
        d = {"W": StateDecl(tuple(self.W0.shape[-2:]))}
        for name, sh in zip(self.layer_names, self.network.layer_shapes()):
            d[name] = StateDecl(sh)
        return d

    def initial_state(self, batch, dtype, device):
        s = {"W": self.W0.to(dtype=dtype, device=device)}
        for name, v in zip(self.layer_names, self._V0_init):
            s[name] = v.to(dtype=dtype, device=device)
        return s

    # ------------------------------------------------------------------ evaluation
    def _input(self, sig):
        if self.input_signal is None:
            return self.measurement(sig)
        if self.input_signal not in sig:
            raise BuildError(f"controller.input_signal {self.input_signal!r} is not a loop signal; have {sorted(sig)}")
        return sig[self.input_signal]

    def _cache(self, s, sig):
        Vs = [s[name] for name in self.layer_names]
        c = sig.get(_CACHE_KEY)
        if c is not None and len(c.weights) == len(Vs) and all(a is b for a, b in zip(c.weights, Vs)):
            return c
        return self.network.hidden_forward(self._input(sig), Vs, derivative=True)

    def output(self, t, s, sig):
        x = self.measurement(sig)
        cache = self._cache(s, sig)
        W = s["W"]
        u_ad = torch.einsum("bm,bmp->bp", cache.phi, W)
        u = -x @ self.K_x.T + sig["r"] @ self.K_r.T - u_ad
        e = x - sig["x_m"]
        out = {"u": u, "e": e, "u_ad": u_ad, "phi": cache.phi, _CACHE_KEY: cache}
        out["rho"] = self.law.rho({"e": e, "x": x, "x_m": sig["x_m"], "r": sig["r"], **_tensors(sig)})
        return out

    def derivative(self, t, s, sig):
        cache = self._cache(s, sig)
        rho = sig["rho"] if "rho" in sig else self.law.rho(sig)
        dW, dVs = self.law.rates(self.network, cache, s["W"], rho)
        d = {"W": dW}
        for name, dv in zip(self.layer_names, dVs):
            d[name] = dv
        return d


def _tensors(sig):
    return {k: v for k, v in sig.items() if isinstance(v, torch.Tensor)}
