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

import importlib

__all__ = ["simulate", "check_size", "SimulationResult", "SimulationNoise", "concat_results", "CHUNK", "DEFAULT_STEPS"]

#: Where each public name lives, imported on first use (PEP 562): the result types need no
#: numba, the simulator compiles its kernels.
_EXPORTS = {
    "._rng": ("CHUNK",),
    ".result": ("SimulationResult", "concat_results"),
    ".simulation": ("DEFAULT_STEPS", "SimulationNoise", "check_size", "simulate"),
}
_ORIGIN = {name: module for module, names in _EXPORTS.items() for name in names}


def __getattr__(name):
    if name not in _ORIGIN:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_ORIGIN[name], __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))

