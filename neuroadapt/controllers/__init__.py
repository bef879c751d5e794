"""Controllers: classical (LQR, PID) and adaptive (MRAC with linear-in-parameters networks, NN-MRAC with an
all-layer-adapted MLP)."""
from .base import Controller
from .linear import LQRController, PID, lqr, lyapunov_P, model_matching_gains
from .mrac import MRAC
from .nn_mrac import NNMRAC

__all__ = ["Controller", "MRAC", "NNMRAC", "LQRController", "PID", "lqr", "lyapunov_P", "model_matching_gains"]
