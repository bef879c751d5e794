"""Reference commands (with analytic derivatives where a controller needs them) and reference models."""
from .analytic import AnalyticSines
from .commands import Command, Constant, Doublet, FilteredStep, Sine, SquareWave, Step, SumOfSines
from .model import ReferenceModel

__all__ = ["Command", "Constant", "Step", "FilteredStep", "Sine", "SumOfSines", "Doublet", "SquareWave",
           "ReferenceModel", "AnalyticSines"]
