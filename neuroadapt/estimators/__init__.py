"""Estimate maps: what a controller *reads* of its parameter estimate.

An estimate map ``θ̂_π = Π(θ̂)`` changes the value a control law uses, not the rate
``dθ̂/dt`` that an adaptive law integrates (that is :mod:`neuroadapt.laws` and its
rate projections).  Yao & Tomizuka's smooth projection (1997, eqs. 3–7 and 43) is the
canonical example: the internal estimate ``θ̂`` may drift, while ``Π(θ̂)`` stays inside a
known box and its derivatives stay bounded.

Every map is written with differentiable torch operations, so a controller that needs
``∂α/∂θ̂`` (backstepping) gets ``Π′`` and higher derivatives from ``torch.func``.
"""
from .maps import EstimateMap, IdentityMap, SmoothBoxProjection

__all__ = ["EstimateMap", "IdentityMap", "SmoothBoxProjection"]
