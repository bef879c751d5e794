"""Controllers: classical (LQR, PID) and adaptive (MRAC)."""
from .base import Controller
from .linear import LQRController, PID, lqr, lyapunov_P, model_matching_gains
from .mrac import MRAC

__all__ = ["Controller", "MRAC", "LQRController", "PID", "lqr", "lyapunov_P", "model_matching_gains"]
