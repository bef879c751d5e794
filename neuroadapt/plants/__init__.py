"""Plant models (``f(t, x, u)``, ``h(t, x)``, nominal models, linearisation)."""
from .base import MatchedUncertaintyPlant, Plant
from .library import DampedPendulum, LinearPlant, ScalarUncertain, StribeckMass, WingRock

__all__ = ["Plant", "MatchedUncertaintyPlant", "LinearPlant", "WingRock", "ScalarUncertain", "StribeckMass",
           "DampedPendulum"]
