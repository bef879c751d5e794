"""State observers and measurement pre-processing blocks for output feedback.

Each is a loop block in the observer slot (``ClosedLoop(..., observer=...)``): it runs after
the plant and before the controller and writes ``xhat`` (or, for the tapped-delay line,
``zeta``); controllers that read :meth:`~neuroadapt.controllers.Controller.measurement` then
use the estimate with no change to their code.
"""
from .bank import ObserverBank
from .base import Observer, linear_model, output_matrix
from .delay_line import TappedDelayLine
from .high_gain import HighGainObserver
from .kalman import DiscreteKalman, KalmanBucy, KalmanFilter, discretize
from .luenberger import Luenberger, lqe_gain, place_observer_gain
from .nlp_adaptive_observer import NLPAdaptiveObserver

__all__ = ["Observer", "Luenberger", "place_observer_gain", "lqe_gain", "KalmanFilter", "DiscreteKalman",
           "KalmanBucy", "discretize", "HighGainObserver", "TappedDelayLine", "ObserverBank", "linear_model",
           "output_matrix", "NLPAdaptiveObserver"]
