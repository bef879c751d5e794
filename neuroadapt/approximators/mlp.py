"""Multilayer perceptron with one or two hidden layers, weights as state of the loop.

The network (Lewis, Yesildirek & Liu 1996; hoseini_farrokhi_nn_output_feedback.md eq. 17)::

    u_ad = Wᵀ σ̄(V_Lᵀ ... σ̄(V_1ᵀ ζ̄))          ζ̄ = [1, x]   (input bias, optional)
                                              σ̄(z) = [1, σ(z)]  (hidden bias, optional)

Two ways to adapt it, both Lyapunov-derived:

* **outer layer only** — the hidden layers keep their initial weights ``V0``; the network
  is then an :class:`~neuroadapt.approximators.Approximator` whose ``features(x)`` are the
  last hidden layer's outputs ``σ̄``, so every law of :mod:`neuroadapt.laws` works unchanged
  with :class:`~neuroadapt.controllers.MRAC`;
* **all layers** — ``W`` and every ``V_l`` are loop states updated by
  :class:`~neuroadapt.laws.two_layer.TwoLayerLaw` (with
  :class:`~neuroadapt.controllers.nn_mrac.NNMRAC`), from the hidden-layer Jacobian
  ``σ'(V_lᵀ ζ̄_l)`` that :meth:`MLP.hidden` returns.

The activation derivative ``σ'`` is computed with :mod:`torch.func` (``jvp`` for an
elementwise activation, ``vmap(jacrev)`` for a general one), so a new activation or a
deeper network needs no hand-derived derivative.

Shapes
------
Per-member weights are batched: ``V_l`` is ``(B, a_l, h_l)`` (or ``(a_l, h_l)`` / ``(1, a_l, h_l)``
shared), with ``a_1 = n + input_bias`` and ``a_l = h_{l−1} + hidden_bias``; ``W`` is
``(B, m, p)`` with ``m = h_L + hidden_bias`` (:attr:`MLP.n_features`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Union

import torch
import torch.autograd.forward_ad as fwAD
from torch.func import jacrev, jvp, vmap

from .._validate import as_tensor, positive
from ..errors import ConfigError
from ..registry import register
from .base import Approximator

Tensor = torch.Tensor


def _tanh(z):
    return torch.tanh(z)


def _sigmoid(z):
    return torch.sigmoid(z)


def _softplus(z):
    return torch.nn.functional.softplus(z)


def _gaussian(z):
    return torch.exp(-z * z)


#: Activations known by name; any elementwise torch function can be passed instead.
ACTIVATIONS: Dict[str, Callable[[Tensor], Tensor]] = {
    "tanh": _tanh,
    "sigmoid": _sigmoid,
    "logistic": _sigmoid,
    "softplus": _softplus,
    "gaussian": _gaussian,
}


@dataclass
class HiddenCache:
    """What one evaluation of the hidden layers produced (all batch-first).

    Attributes
    ----------
    inputs : list of (B, a_l)
        Input ``ζ̄_l`` of each hidden layer (bias entry included when used).
    z : list of (B, h_l)
        Pre-activations ``z_l = V_lᵀ ζ̄_l``.
    sigma : list of (B, h_l)
        Activations ``σ(z_l)``.
    dsigma : list of (B, h_l) or (B, h_l, h_l), or None
        ``σ'(z_l)``: the diagonal for an elementwise activation, the full Jacobian otherwise.
    phi : (B, m)
        Output features ``σ̄(z_L)`` (what the outer layer ``W`` multiplies).
    """

    inputs: List[Tensor]
    z: List[Tensor]
    sigma: List[Tensor]
    dsigma: Optional[List[Tensor]]
    phi: Tensor
    weights: List[Tensor] = field(default_factory=list)


class MLP(Approximator):
    """Multilayer perceptron ``Wᵀ σ̄(V_Lᵀ … σ̄(V_1ᵀ ζ̄))`` with 1 or 2 hidden layers.

    Parameters
    ----------
    n_inputs : int
        Size ``n`` of the input ``x`` (the plant state, or a tapped-delay vector ζ).
    hidden : int or sequence of int
        Hidden layer sizes, one or two entries (``10`` or ``(10, 6)``).
    activation : str or callable
        ``"tanh"``, ``"sigmoid"`` (``"logistic"``), ``"softplus"``, ``"gaussian"`` or any torch
        function ``(…) -> (…)``; it is applied as ``σ(α z)``.  Its derivative is never hand-coded.
    alpha : float
        Slope ``α`` of the activation, ``σ(α z)`` (hoseini_farrokhi §2.4).
    input_bias : bool
        Prepend a constant 1 to the input (``ζ̄ = [1, x]``); Hoseini's ζ already contains it.
    hidden_bias : bool
        Prepend a constant 1 to each hidden layer's output (``σ̄ = [1, σ]``): thresholds of the next layer.
    V0 : array or sequence of arrays, optional
        Hidden-layer weights ``V_l`` of shapes ``(a_l, h_l)``; random uniform in
        ``[−init_scale, init_scale]`` (seeded) when omitted.  For outer-layer-only adaptation
        they stay fixed; for all-layer adaptation they are the initial values.
    init_scale : float
        Half-width of the random initial hidden weights.
    seed : int
        Seed of the random initial weights.
    elementwise : bool, optional
        Whether the activation acts elementwise (diagonal Jacobian).  Checked on a probe when
        omitted; a non-elementwise activation gets its full Jacobian by ``vmap(jacrev)``.
    backend : {"forward_ad", "func"}
        How ``σ'`` of an elementwise activation is computed (see :meth:`activation_and_derivative`).

    Attributes
    ----------
    n_features : int
        ``m = h_L + hidden_bias``, the rows of the outer weights ``W``.
    """

    def __init__(self, n_inputs: int, hidden: Union[int, Sequence[int]] = 10,
                 activation: Union[str, Callable[[Tensor], Tensor]] = "tanh", alpha: float = 1.0,
                 input_bias: bool = True, hidden_bias: bool = True, V0=None, init_scale: float = 1.0,
                 seed: int = 0, elementwise: Optional[bool] = None, backend: str = "forward_ad"):
        super().__init__()
        if backend not in ("forward_ad", "func"):
            raise ConfigError("network.backend", f"must be 'forward_ad' or 'func', got {backend!r}")
        self.backend = backend
        if int(n_inputs) < 1:
            raise ConfigError("network.n_inputs", f"must be >= 1, got {n_inputs!r}")
        hid = [int(hidden)] if isinstance(hidden, (int, float)) else [int(h) for h in hidden]
        if len(hid) not in (1, 2) or any(h < 1 for h in hid):
            raise ConfigError("network.hidden", f"expected one or two positive layer sizes, got {hidden!r}")
        if isinstance(activation, str):
            if activation not in ACTIVATIONS:
                raise ConfigError("network.activation", f"unknown activation {activation!r}; known: "
                                                        f"{', '.join(sorted(ACTIVATIONS))} (or a callable)")
            self.activation_name = activation
            act = ACTIVATIONS[activation]
        elif callable(activation):
            self.activation_name = getattr(activation, "__name__", type(activation).__name__)
            act = activation
        else:
            raise ConfigError("network.activation", f"expected a name or a callable, got {activation!r}")
        self.alpha = positive(alpha, "network.alpha")
        a = self.alpha
        self._act = act
        self.sigma_fn: Callable[[Tensor], Tensor] = (lambda z: act(a * z)) if a != 1.0 else act
        self.n_inputs = int(n_inputs)
        self.hidden = tuple(hid)
        self.input_bias = bool(input_bias)
        self.hidden_bias = bool(hidden_bias)
        self.n_features = hid[-1] + int(self.hidden_bias)
        self.n_layers = len(hid)
        shapes = self.layer_shapes()
        if V0 is None:
            g = torch.Generator().manual_seed(int(seed))
            s = positive(init_scale, "network.init_scale")
            V0 = [(2.0 * torch.rand(sh, generator=g, dtype=torch.float64) - 1.0) * s for sh in shapes]
        else:
            if isinstance(V0, (torch.Tensor,)) or (len(shapes) == 1 and _is_matrix_like(V0)):
                V0 = [V0]
            V0 = list(V0)
            if len(V0) != len(shapes):
                raise ConfigError("network.V0", f"expected {len(shapes)} hidden weight matrices, got {len(V0)}")
            V0 = [as_tensor(v, f"network.V0[{i}]") for i, v in enumerate(V0)]
            for i, (v, sh) in enumerate(zip(V0, shapes)):
                if tuple(v.shape) != sh:
                    raise ConfigError(f"network.V0[{i}]", f"expected shape {sh}, got {tuple(v.shape)}")
        for i, v in enumerate(V0):
            self.register_buffer(f"V0_{i + 1}", v.clone())
        if elementwise is None:
            elementwise = _probe_elementwise(self.sigma_fn, max(hid))
        self.elementwise = bool(elementwise)

    # ------------------------------------------------------------------ layout
    def layer_shapes(self) -> List[tuple]:
        """Shapes ``(a_l, h_l)`` of the hidden weight matrices ``V_l``."""
        shapes = []
        a = self.n_inputs + int(self.input_bias)
        for h in self.hidden:
            shapes.append((a, h))
            a = h + int(self.hidden_bias)
        return shapes

    def layer_names(self) -> List[str]:
        """State names of the hidden weights: ``["V"]`` for one hidden layer, ``["V1", "V2"]`` for two."""
        return ["V"] if self.n_layers == 1 else [f"V{i + 1}" for i in range(self.n_layers)]

    @property
    def V0(self) -> List[Tensor]:
        """Initial (for outer-layer-only adaptation: fixed) hidden weights."""
        return [getattr(self, f"V0_{i + 1}") for i in range(self.n_layers)]

    # ------------------------------------------------------------------ σ and σ'
    def activation(self, z: Tensor) -> Tensor:
        """``σ(α z)``, elementwise over ``z``."""
        return self.sigma_fn(z)

    def activation_and_derivative(self, z: Tensor):
        """``(σ(z), σ'(z))`` by forward-mode automatic differentiation; no derivative is written by hand.

        ``z`` is ``(B, h)``.  For an elementwise activation ``σ'`` is ``(B, h)``, the Jacobian's
        diagonal, from one Jacobian-vector product with a tangent of ones: with ``backend="func"``
        :func:`torch.func.jvp`, with ``backend="forward_ad"`` (default) the same forward-mode dual
        numbers through :mod:`torch.autograd.forward_ad` directly, which skips ``torch.func``'s
        per-call transform set-up (about 20 µs instead of 110 µs per call; the values are identical).
        For a general activation ``σ'`` is the full Jacobian ``(B, h, h)`` by
        ``torch.func.vmap(torch.func.jacrev(σ))``.
        """
        if self.elementwise:
            if self.backend == "func":
                return jvp(self.sigma_fn, (z,), (torch.ones_like(z),))
            with fwAD.dual_level():
                out = self.sigma_fn(fwAD.make_dual(z, torch.ones_like(z)))
                s, ds = fwAD.unpack_dual(out)
            if ds is None:  # the activation does not depend on z (a constant)
                ds = torch.zeros_like(s)
            return s, ds
        s = self.sigma_fn(z)
        J = vmap(jacrev(self.sigma_fn))(z)
        return s, J

    # ------------------------------------------------------------------ evaluation
    def _prep_weights(self, Vs, B: int) -> List[Tensor]:
        if Vs is None:
            Vs = self.V0
        out = []
        for v in Vs:
            if v.ndim == 2:
                v = v.unsqueeze(0)
            out.append(v)
        return out

    def hidden_forward(self, x: Tensor, Vs: Optional[Sequence[Tensor]] = None, derivative: bool = False) -> HiddenCache:
        """Evaluate the hidden layers.

        Parameters
        ----------
        x : (B, n)
        Vs : sequence of (B | 1, a_l, h_l) or (a_l, h_l), optional
            Hidden weights (per member); the network's ``V0`` when omitted.
        derivative : bool
            Also compute ``σ'(z_l)`` for every layer (what the two-layer laws need).
        """
        B = x.shape[0]
        Vs = self._prep_weights(Vs, B)
        if x.shape[-1] != self.n_inputs:
            raise ConfigError("network.n_inputs", f"network expects {self.n_inputs} inputs, got x of shape "
                                                  f"{tuple(x.shape)}")
        one = torch.ones(B, 1, dtype=x.dtype, device=x.device)
        h = torch.cat([one, x], dim=1) if self.input_bias else x
        inputs, zs, sig, dsig = [], [], [], ([] if derivative else None)
        for v in Vs:
            inputs.append(h)
            v = v.to(x.dtype)
            z = torch.einsum("ba,bah->bh", h, v.expand(B, -1, -1)) if v.shape[0] != 1 else h @ v[0]
            if derivative:
                s, ds = self.activation_and_derivative(z)
                dsig.append(ds)
            else:
                s = self.sigma_fn(z)
            zs.append(z)
            sig.append(s)
            h = torch.cat([one, s], dim=1) if self.hidden_bias else s
        return HiddenCache(inputs, zs, sig, dsig, h, list(Vs))

    def features(self, x: Tensor) -> Tensor:
        """Hidden features ``σ̄`` with the fixed initial hidden weights ``V0``: ``(B, n) -> (B, m)``.

        This makes the MLP an :class:`Approximator` for outer-layer-only adaptation.
        """
        return self.hidden_forward(x).phi

    def output(self, x: Tensor, W: Tensor, Vs: Optional[Sequence[Tensor]] = None) -> Tensor:
        """Network output ``Wᵀ σ̄(…)``: ``(B, p)``; ``W`` ``(B, m, p)`` or ``(m, p)``."""
        phi = self.hidden_forward(x, Vs).phi
        return phi @ W if W.ndim == 2 else torch.einsum("bm,bmp->bp", phi, W)

    # ------------------------------------------------------------------ what the two-layer laws read
    def linearized_features(self, cache: HiddenCache) -> Tensor:
        """``σ̄'(z_L) z_L`` (B, m): the term Lewis–Yesildirek–Liu subtract from ``σ̄`` in the outer law,
        ``σ̂ − σ̂' V̂ᵀ ζ`` (hoseini_farrokhi eq. 20/24).  The bias entry has zero derivative."""
        z, ds = cache.z[-1], cache.dsigma[-1]
        lin = ds * z if ds.ndim == 2 else torch.einsum("bij,bj->bi", ds, z)
        if self.hidden_bias:
            lin = torch.cat([torch.zeros_like(lin[:, :1]), lin], dim=1)
        return lin

    def backprop(self, cache: HiddenCache, W: Tensor, rho: Tensor) -> List[Tensor]:
        """Gradients ``∂(ρᵀ u_ad)/∂V_l`` for every hidden layer, by the chain rule through ``σ'``.

        For one hidden layer this is ``ζ̄ (σ'ᵀ W ρ)ᵀ``, the ``V`` direction of hoseini_farrokhi eq. 24.

        Parameters
        ----------
        cache : HiddenCache
            From :meth:`hidden_forward` with ``derivative=True``.
        W : (B, m, p)
        rho : (B, p)
            The error signal the law is driven by (``BᵀPe`` in MRAC).

        Returns
        -------
        list of (B, a_l, h_l)
        """
        if cache.dsigma is None:
            raise ValueError("backprop needs a HiddenCache computed with derivative=True")
        hb = int(self.hidden_bias)
        if W.ndim == 2:
            W = W.unsqueeze(0)
        g = torch.einsum("bmp,bp->bm", W.expand(rho.shape[0], -1, -1), rho)[:, hb:]  # ∂(ρᵀu)/∂σ_L
        grads: List[Tensor] = [None] * self.n_layers
        for l in range(self.n_layers - 1, -1, -1):
            ds = cache.dsigma[l]
            delta = ds * g if ds.ndim == 2 else torch.einsum("bji,bj->bi", ds, g)  # ∂(ρᵀu)/∂z_l
            grads[l] = cache.inputs[l].unsqueeze(2) * delta.unsqueeze(1)
            if l > 0:
                V = cache.weights[l].to(delta.dtype)
                V = V.expand(delta.shape[0], -1, -1)
                g = torch.einsum("bah,bh->ba", V, delta)[:, hb:]
        return grads

    def describe(self) -> dict:
        return {"type": "mlp", "n_inputs": self.n_inputs, "hidden": list(self.hidden),
                "activation": self.activation_name, "alpha": self.alpha, "input_bias": self.input_bias,
                "hidden_bias": self.hidden_bias}


def _is_matrix_like(v) -> bool:
    try:
        import numpy as np

        return np.asarray(v, dtype=float).ndim == 2
    except (TypeError, ValueError):
        return False


def _probe_elementwise(fn, h: int) -> bool:
    """True when ``fn``'s Jacobian at a random point is diagonal (an elementwise activation)."""
    g = torch.Generator().manual_seed(12345)
    z = torch.randn(max(h, 2), generator=g, dtype=torch.float64)
    with torch.no_grad():
        J = jacrev(fn)(z)
    if J.shape != (z.numel(), z.numel()):
        raise ConfigError("network.activation", f"must map a vector to a vector of the same size; "
                                                f"Jacobian shape {tuple(J.shape)}")
    off = J - torch.diag(torch.diagonal(J))
    return bool(off.abs().max() <= 1e-12 * max(1.0, J.abs().max().item()))


@register("network", "mlp")
def mlp(hidden=10, activation: str = "tanh", alpha: float = 1.0, input_bias: bool = True, hidden_bias: bool = True,
        V0=None, init_scale: float = 1.0, seed: int = 0, n_inputs: Optional[int] = None, plant=None) -> MLP:
    """MLP for configs: ``n_inputs`` defaults to the plant's state size; ``activation`` is a name or an
    import path ``"module:function"``.  See :class:`MLP`."""
    if n_inputs is None:
        if plant is None:
            raise ConfigError("network.n_inputs", "required when no plant is given")
        n_inputs = plant.n_states
    act = activation
    if isinstance(act, str) and ":" in act:
        from ..registry import lookup

        act = lookup("network", act, field="network.activation")
    return MLP(n_inputs, hidden, act, alpha, input_bias, hidden_bias, V0, init_scale, seed)
