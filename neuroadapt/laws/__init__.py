"""Adaptive laws: composable terms, projection, dead zone, two-layer MLP tuning."""
from .base import AdaptiveLaw, DeadZone, LawTerm, Projection
from .concurrent_learning import ConcurrentLearning
from .projection import BoxProjection, NormBallProjection
from .terms import EModification, Gradient, OptimalControlModification, OutputWeighting, SigmaModification
from .two_layer import TwoLayerLaw

__all__ = ["AdaptiveLaw", "LawTerm", "Projection", "DeadZone", "Gradient", "SigmaModification", "EModification",
           "OptimalControlModification", "OutputWeighting", "NormBallProjection", "BoxProjection", "TwoLayerLaw",
           "ConcurrentLearning"]
