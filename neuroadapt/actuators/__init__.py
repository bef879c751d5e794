"""Actuator nonlinearities and adaptive inverses: blocks between the controller and the plant.

The loop applies ``ClosedLoop(..., actuators=[a0, a1, ...])`` in order to the signal
``u_plant`` (see :mod:`neuroadapt.actuators.nonlinearities`).
"""
from .adaptive_inverse import (ADAPTATION_SIGNAL, AdaptiveDeadZoneInverse, DeadZoneParameterBox,
                               box_error_bound, break_point_estimates, dead_zone_inverse, inverse_error,
                               inverse_error_bound)
from .nonlinearities import Actuator, Backlash, DeadZone, Saturation

__all__ = ["ADAPTATION_SIGNAL", "Actuator", "AdaptiveDeadZoneInverse", "Backlash", "DeadZone",
           "DeadZoneParameterBox", "Saturation", "box_error_bound", "break_point_estimates",
           "dead_zone_inverse", "inverse_error", "inverse_error_bound"]
