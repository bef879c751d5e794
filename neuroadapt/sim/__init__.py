"""The closed loop: blocks, integrators, trajectories."""
from .block import Block, Signals, State, StateDecl, batched
from .integrators import STEPPERS, euler_step, heun_step, odeint_fixed, rk4_step
from .loop import ClosedLoop, SimResult
from .trajectory import Trajectory

__all__ = ["Block", "StateDecl", "Signals", "State", "batched", "ClosedLoop", "SimResult", "Trajectory",
           "rk4_step", "euler_step", "heun_step", "odeint_fixed", "STEPPERS"]
