"""Reference model block ``dx_m/dt = A_m x_m + B_m r``."""
from __future__ import annotations



import torch

from .._validate import as_tensor, check_hurwitz, positive
from ..errors import BuildError, ConfigError
from ..registry import register
from ..sim.block import Block, StateDecl


@register("ref_model", "linear")
class ReferenceModel(Block):
    """Linear reference model (Nguyen 2008 eq. 5): ``dx_m/dt = A_m x_m + B_m r``.

    Parameters
    ----------
    A_m : (n, n)
        Hurwitz state matrix (checked).
    B_m : (n, p) or (n,)
    x_m0 : (n,) or (B, n), optional
        Initial state (zeros).

    Writes the signal ``x_m``; reads ``r``.
    """

    def __init__(self, A_m, B_m, x_m0=None):
        super().__init__()
        A_m = as_tensor(A_m, "ref_model.A_m", ndim=2)
        check_hurwitz(A_m, "ref_model.A_m")
        B_m = as_tensor(B_m, "ref_model.B_m")
        if B_m.ndim == 1:
            B_m = B_m.reshape(-1, 1)
        if B_m.shape[0] != A_m.shape[0]:
            raise ConfigError("ref_model.B_m", f"expected {A_m.shape[0]} rows, got shape {tuple(B_m.shape)}")
        self.n = A_m.shape[0]
        x_m0 = torch.zeros(self.n, dtype=torch.float64) if x_m0 is None else as_tensor(x_m0, "ref_model.x_m0")
        if x_m0.ndim not in (1, 2) or x_m0.shape[-1] != self.n:
            raise ConfigError("ref_model.x_m0", f"expected {self.n} entries (or a (B, {self.n}) array), got shape "
                                                f"{tuple(x_m0.shape)}")
        self.register_buffer("A_m", A_m)
        self.register_buffer("B_m", B_m)
        self.register_buffer("x_m0", x_m0)

    @classmethod
    def second_order(cls, omega_n: float = 1.0, zeta: float = 0.707, x_m0=None) -> "ReferenceModel":
        """``A_m = [[0, 1], [−ω_n², −2ζω_n]]``, ``B_m = [0, ω_n²]`` (unit DC gain from r to x_m1)."""
        w = positive(omega_n, "ref_model.omega_n")
        z = positive(zeta, "ref_model.zeta")
        return cls([[0.0, 1.0], [-w * w, -2.0 * z * w]], [[0.0], [w * w]], x_m0)

    @classmethod
    def first_order(cls, a_m: float = -1.0, b_m: float = 1.0, x_m0=None) -> "ReferenceModel":
        """Scalar model ``dx_m/dt = a_m x_m + b_m r``."""
        return cls([[float(a_m)]], [[float(b_m)]], x_m0)

    def bind(self, loop):
        if loop.reference is None:
            raise BuildError("ref_model: a reference model needs a reference command r(t) (config key 'reference')")

    def state_decl(self):
        return {"x_m": StateDecl((self.n,))}

    def initial_state(self, batch, dtype, device):
        return {"x_m": self.x_m0.to(dtype=dtype, device=device)}

    reads = ()
    writes = ("x_m",)

    def output(self, t, s, sig):
        return {"x_m": s["x_m"]}

    def derivative(self, t, s, sig):
        r = sig["r"]
        if r.shape[-1] != self.B_m.shape[1]:
            raise BuildError(f"ref_model.B_m has {self.B_m.shape[1]} column(s) but the reference has {r.shape[-1]} channel(s)")
        return {"x_m": s["x_m"] @ self.A_m.T + r @ self.B_m.T}




@register("ref_model", "second_order")
def second_order(omega_n: float = 1.0, zeta: float = 0.707, x_m0=None) -> ReferenceModel:
    """Second-order model from natural frequency ω_n (rad/s) and damping ζ (see :meth:`ReferenceModel.second_order`)."""
    return ReferenceModel.second_order(omega_n, zeta, x_m0)


@register("ref_model", "first_order")
def first_order(a_m: float = -1.0, b_m: float = 1.0, x_m0=None) -> ReferenceModel:
    """Scalar model ``dx_m/dt = a_m x_m + b_m r``."""
    return ReferenceModel.first_order(a_m, b_m, x_m0)
