"""The N-agent Monte Carlo engine: Euler-Maruyama of the finite population, with costs and
statistics accumulated on the fly, reproducible parallel random streams and an optional
synchronous coupling to the mean field limit; on an interaction network (``network=``) every agent
feeds back on its own neighbour mean (``O(N x degree)`` per step, the same streams and
reproducibility).

>>> from beamswarm.engine import simulate
>>> res = simulate(model, "mfg", n_agents=1000, replicates=20, rng=1)  # doctest: +SKIP
>>> res.cost_mean, res.cost_stderr  # doctest: +SKIP
>>> ring = simulate(model, "mfg", n_agents=1000, replicates=20, rng=1,
...                 network=NetworkSpec(kind="ring", degree=4))  # doctest: +SKIP
>>> ring.cost_agents_mean, ring.cost_agents_stderr  # doctest: +SKIP
"""

from ._rng import CHUNK
from .result import SimulationResult, concat_results
from .simulate import DEFAULT_STEPS, SimulationNoise, check_size, simulate

__all__ = ["simulate", "check_size", "SimulationResult", "SimulationNoise", "concat_results", "CHUNK", "DEFAULT_STEPS"]
