"""Reference commands and reference models."""
from .commands import Command, Constant, Doublet, FilteredStep, Sine, SquareWave, Step, SumOfSines
from .model import ReferenceModel

__all__ = ["Command", "Constant", "Step", "FilteredStep", "Sine", "SumOfSines", "Doublet", "SquareWave",
           "ReferenceModel"]
