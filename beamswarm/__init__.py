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
    Monte Carlo beside exact theory (:mod:`beamswarm.comparison`): one check per quantity (:mod:`beamswarm.checks`: Check,
    JointTest), a joint verdict
nash_equilibrium, NashEquilibrium, nash_scan
    the N-player game's own exact Nash equilibria (closed- and open-loop), and the finite-N errors
sweep, SweepResult, run_sweep, open_sweep, load_sweep
    N-sweeps in memory, and into a resumable folder (:mod:`beamswarm.sweeps`)

Modules and the functions they hold have distinct names (``beamswarm.comparison`` holds
``compare``, ``beamswarm.sweeps`` holds ``sweep``), so ``import beamswarm.sweeps.core`` and
``beamswarm.sweep`` both mean what they say.

Statistical assertions for test suites are in :mod:`beamswarm.testing` (with a pytest plugin,
:mod:`beamswarm.pytest_plugin`).
"""

import importlib

from .errors import BeamswarmError, ModelError, ScenarioError, SimulationError, SolverError

__version__ = "0.1.0"

__all__ = [
    "LQModel", "Scenario", "load_scenario", "optical_beam_model",
    "solve", "price_of_anarchy", "METHODS", "MeanFieldSolution", "PriceOfAnarchy", "limit_cost",
    "AffinePolicy", "build_policy", "POLICIES",
    "simulate", "SimulationResult", "concat_results",
    "exact_cost", "best_response", "exploitability", "social_optimum",
    "compare", "Comparison",
    "nash_equilibrium", "NashEquilibrium", "nash_scan",
    "sweep", "SweepResult", "run_sweep", "open_sweep", "load_sweep",
    "BeamswarmError", "ModelError", "ScenarioError", "SimulationError", "SolverError",
]

#: Where each public name lives. Imported on first use (PEP 562), so that ``import beamswarm``
#: and the command line load numpy, scipy and numba only when a computation needs them.
_EXPORTS = {
    ".model": ("LQModel", "Scenario", "load_scenario", "optical_beam_model"),
    ".meanfield": ("solve", "price_of_anarchy", "METHODS", "MeanFieldSolution", "PriceOfAnarchy", "limit_cost"),
    ".policy": ("AffinePolicy", "build_policy", "POLICIES"),
    ".engine": ("simulate", "SimulationResult", "concat_results"),
    ".exact": ("exact_cost", "best_response", "exploitability", "social_optimum"),
    ".comparison": ("compare", "Comparison"),
    ".nash": ("nash_equilibrium", "NashEquilibrium", "nash_scan"),
    ".sweeps": ("sweep", "SweepResult", "run_sweep", "open_sweep", "load_sweep"),
}
_ORIGIN = {name: module for module, names in _EXPORTS.items() for name in names}
#: Submodules reachable as attributes (``beamswarm.meanfield``) without an import of their own.
_SUBMODULES = ("budget", "checks", "cli", "comparison", "defaults", "engine", "errors", "exact", "link", "meanfield",
               "model", "nash", "network", "plotting", "policy", "stats", "sweeps", "tables", "testing")


def __getattr__(name):
    if name in _ORIGIN:
        value = getattr(importlib.import_module(_ORIGIN[name], __name__), name)
    elif name in _SUBMODULES:
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__) | set(_SUBMODULES))

