"""The N-agent Monte Carlo engine: Euler-Maruyama of the finite population, with costs and
statistics accumulated on the fly, reproducible parallel random streams and an optional
synchronous coupling to the mean field limit.

>>> from beamswarm.engine import simulate
>>> res = simulate(model, "mfg", n_agents=1000, replicates=20, rng=1)  # doctest: +SKIP
>>> res.cost_mean, res.cost_stderr  # doctest: +SKIP
"""

from ._rng import CHUNK
from .result import SimulationResult, concat_results
from .simulate import DEFAULT_STEPS, SimulationNoise, check_size, simulate

__all__ = ["simulate", "check_size", "SimulationResult", "SimulationNoise", "concat_results", "CHUNK", "DEFAULT_STEPS"]
