"""Function approximators whose weights the adaptive laws update online."""
from .base import Approximator
from .rbf import GaussianRBF, KnownRegressor, PlantRegressor

__all__ = ["Approximator", "GaussianRBF", "KnownRegressor", "PlantRegressor"]
