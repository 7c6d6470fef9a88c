"""Model description and scenario loading."""

from ._model import LQModel
from .timevar import Schedule, TimeVaryingLQModel
from .optical import LosBlock, PointingBlock, QuadraticCost, noise_loading, optical_beam_model
from .scenario import Scenario, load_scenario

__all__ = [
    "LQModel",
    "PointingBlock",
    "LosBlock",
    "QuadraticCost",
    "optical_beam_model",
    "noise_loading",
    "Scenario",
    "load_scenario",
    "Schedule",
    "TimeVaryingLQModel",
]
