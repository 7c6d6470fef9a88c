"""Mean field solvers (MFG and MFC) and the price of anarchy.

- :func:`solve` with a method from the registry :data:`SOLVERS` (names :data:`METHODS`);
  the solver contract is in :mod:`beamswarm.meanfield.solver`;
- :func:`decoupling_solution`: the dense, cached decoupling solution (the reference, and the
  source of the mean field policies' gains);
- :func:`price_of_anarchy` and :class:`PriceOfAnarchy` (shared with the finite-N theory);
- :func:`limit_cost`: the exact mean field limit cost of any affine policy.
"""

from .decoupling import DenseSolution, decoupling_solution
from .policy_cost import limit_cost
from .poa import PriceOfAnarchy, block_model, price_of_anarchy, state_blocks
from .solver import (
    DEFAULT_STEPS, METHODS, SOLVERS, STATUS_CONVERGED, STATUS_MAX_ITERATIONS, STATUS_STALLED, MeanFieldSolution,
    MethodOutput, SolverMethod, solve,
)

__all__ = ["solve", "METHODS", "SOLVERS", "SolverMethod", "MethodOutput", "DEFAULT_STEPS", "MeanFieldSolution",
           "STATUS_CONVERGED", "STATUS_MAX_ITERATIONS", "STATUS_STALLED",
           "decoupling_solution", "DenseSolution", "price_of_anarchy", "PriceOfAnarchy", "state_blocks", "block_model",
           "limit_cost"]
