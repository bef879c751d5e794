"""Function approximators whose weights the adaptive laws update online."""
from .base import Approximator
from .fuzzy import FuzzyBasis
from .mlp import MLP, HiddenCache
from .rbf import GaussianRBF, KnownRegressor, PlantRegressor
from .states import StateFeatures
from .takagi_sugeno import TakagiSugeno

__all__ = ["Approximator", "GaussianRBF", "KnownRegressor", "PlantRegressor", "MLP", "HiddenCache", "FuzzyBasis",
           "TakagiSugeno", "StateFeatures"]
