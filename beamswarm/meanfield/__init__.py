"""Mean field solvers (MFG and MFC) and the price of anarchy."""

from .poa import PriceOfAnarchy, block_model, price_of_anarchy, state_blocks
from .solve import DEFAULT_STEPS, METHODS, MeanFieldSolution, solve

__all__ = ["solve", "METHODS", "DEFAULT_STEPS", "MeanFieldSolution", "price_of_anarchy", "PriceOfAnarchy",
           "state_blocks", "block_model"]
