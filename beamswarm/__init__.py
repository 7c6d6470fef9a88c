"""beamswarm: mean field theory checked against brute-force N-agent Monte Carlo.

Public API
----------
LQModel, load_scenario, optical_beam_model
    model description and scenario files
solve, price_of_anarchy, METHODS, MeanFieldSolution, PriceOfAnarchy, limit_cost
    mean field solvers
AffinePolicy, build_policy, POLICIES
    feedback policies
simulate, SimulationResult, concat_results
    the Monte Carlo engine
exact_cost, best_response, exploitability, social_optimum
    exact finite-N theory
compare, Comparison
    Monte Carlo beside exact theory: z-scores, p-values, a joint verdict
sweep, SweepResult, run_sweep, open_sweep, load_sweep
    N-sweeps in memory, and into a resumable folder

Statistical assertions for test suites are in :mod:`beamswarm.testing` (with a pytest plugin,
:mod:`beamswarm.pytest_plugin`).
"""

from .errors import BeamswarmError, ModelError, ScenarioError, SimulationError, SolverError
from .meanfield import METHODS, MeanFieldSolution, PriceOfAnarchy, price_of_anarchy, solve
from .meanfield.policy_cost import limit_cost
from .model import LQModel, Scenario, load_scenario, optical_beam_model
from .policy import POLICIES, AffinePolicy, build_policy
from .engine import SimulationResult, concat_results, simulate
from .exact import best_response, exact_cost, exploitability, social_optimum
from .compare import Comparison, compare
from .sweep import SweepResult, load_sweep, open_sweep, run_sweep, sweep

__version__ = "0.1.0"

__all__ = [
    "LQModel", "Scenario", "load_scenario", "optical_beam_model",
    "solve", "price_of_anarchy", "METHODS", "MeanFieldSolution", "PriceOfAnarchy", "limit_cost",
    "AffinePolicy", "build_policy", "POLICIES",
    "simulate", "SimulationResult", "concat_results",
    "exact_cost", "best_response", "exploitability", "social_optimum",
    "compare", "Comparison",
    "sweep", "SweepResult", "run_sweep", "open_sweep", "load_sweep",
    "BeamswarmError", "ModelError", "ScenarioError", "SimulationError", "SolverError",
]
