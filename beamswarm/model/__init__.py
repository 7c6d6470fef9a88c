"""Model description and scenario loading."""

from ._model import LQModel, power_rate
from .timevar import Schedule, TimeVaryingLQModel
from .optical import LosBlock, PointingBlock, QuadraticCost, noise_loading, optical_beam_model
from .scenario import Scenario, load_scenario

__all__ = [
    "LQModel",
    "power_rate",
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
