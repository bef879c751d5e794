"""neuroadapt: neural and classical adaptive control in one batched closed loop.

The curated public API; every name below is documented in its own module.

>>> import neuroadapt as na
>>> net = na.GaussianRBF.grid([-2, -2], [2, 2], 7, width=0.8)
>>> law = na.AdaptiveLaw(10.0, [na.Gradient(), na.SigmaModification(0.01)])
>>> loop = na.ClosedLoop(na.WingRock(), na.MRAC(net, law), reference=na.Sine(1.0, 0.5),
...                      ref_model=na.ReferenceModel.second_order(1.0, 0.707))
"""
__version__ = "0.1.0"

from .approximators import Approximator, GaussianRBF, KnownRegressor, PlantRegressor
from .controllers import MRAC, PID, Controller, LQRController, lqr, lyapunov_P
from .errors import BuildError, ConfigError, NeuroadaptError
from .laws import (AdaptiveLaw, BoxProjection, DeadZone, EModification, Gradient, LawTerm, NormBallProjection,
                   OptimalControlModification, OutputWeighting, Projection, SigmaModification)
from .plants import DampedPendulum, LinearPlant, MatchedUncertaintyPlant, Plant, ScalarUncertain, StribeckMass, WingRock
from .reference import (Command, Constant, Doublet, FilteredStep, ReferenceModel, Sine, SquareWave, Step,
                        SumOfSines)
from .registry import register
from .sim import Block, ClosedLoop, SimResult, StateDecl, Trajectory

__all__ = [
    "Approximator", "GaussianRBF", "KnownRegressor", "PlantRegressor",
    "Controller", "MRAC", "PID", "LQRController", "lqr", "lyapunov_P",
    "NeuroadaptError", "ConfigError", "BuildError",
    "AdaptiveLaw", "LawTerm", "Projection", "DeadZone", "Gradient", "SigmaModification", "EModification",
    "OptimalControlModification", "OutputWeighting", "NormBallProjection", "BoxProjection",
    "Plant", "MatchedUncertaintyPlant", "LinearPlant", "WingRock", "ScalarUncertain", "StribeckMass",
    "DampedPendulum",
    "Command", "Constant", "Step", "FilteredStep", "Sine", "SumOfSines", "Doublet", "SquareWave", "ReferenceModel",
    "register", "Block", "StateDecl", "ClosedLoop", "SimResult", "Trajectory",
]
