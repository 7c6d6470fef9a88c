"""The default step policy: how many time steps a computation uses when nobody says.

One rule for every entry point (library, CLI, sweeps):

1. an explicit ``steps=`` argument (``--steps`` on the command line) wins;
2. else the scenario's own table: ``[solver] steps`` for the mean field solvers, ``[run] steps``
   for Monte Carlo (``simulate``, ``compare``, ``sweep``, studies);
3. else the constants below: :data:`SOLVER_STEPS` for the solvers' time grid (their error
   is ``O(dt^2)`` or better, so a fine grid is cheap) and :data:`SIMULATION_STEPS` for Monte
   Carlo (its discretization bias is ``O(dt)`` and every step costs ``N`` agent-updates; the
   exact theory is evaluated at the run's own ``dt``, so the comparison is unbiased whatever
   the choice).

``beamswarm bench`` is a benchmark, not a computation, and times a fixed
:data:`BENCH_STEPS`-step run.

The names the command line offers as choices (:data:`POLICIES`, :data:`SOLVER_METHODS`) and
the benchmark's defaults live here too: this module imports nothing, so building the parser
(and ``beamswarm --help``) needs neither numpy nor the library.
"""

from __future__ import annotations

#: Intervals of the mean field solvers' time grid ``t_i = i T / K``.
SOLVER_STEPS = 2000
#: Euler-Maruyama steps of a Monte Carlo run.
SIMULATION_STEPS = 1000

#: The mean field policies by name (:func:`beamswarm.policy.build_policy`).
POLICIES = ("mfg", "mfg-feedback", "mfc", "mfc-feedback")
#: The N-player game's own equilibria (closed-loop and open-loop Nash at the run's N,
#: :mod:`beamswarm.nash`): named policies that need ``n_agents``.
NASH_POLICIES = ("nash", "nash-open-loop")
#: The mean field solvers' methods, in the order of their registry
#: :data:`beamswarm.meanfield.SOLVERS`.
SOLVER_METHODS = ("decoupling", "fixed-point", "newton", "direct")
#: Population sizes and Euler steps of ``beamswarm bench`` (:func:`beamswarm.engine.bench.run_bench`).
BENCH_AGENTS = (100_000, 1_000_000)
BENCH_STEPS = 200
#: Engine threads when none are given, in the library and the CLI alike: None, every CPU of
#: the process (``os.cpu_count()``); a sweep on an executor or a cluster runs 1 per unit.
THREADS = None
#: The Monte Carlo engine's normal sampler (:mod:`beamswarm.engine._normal`): ``"lanes"``, vectorised
#: SFC64 lanes; ``"sfc64"`` is the original scalar sampler. Sweeps record it in every batch, so a
#: folder written with the other sampler is refused rather than mixed.
SAMPLER = "lanes"
#: The samplers by name (:data:`beamswarm.engine._normal.SAMPLERS`).
SAMPLERS = ("lanes", "sfc64")
#: The family-wise significance level of every joint test of Monte Carlo against exact values
#: unless given (comparisons, link reports, sweep gap tests, studies, the pytest plugin's session
#: summary): :data:`beamswarm.checks.DEFAULT_ALPHA`.
DEFAULT_ALPHA = 0.01


#: Points of a Monte Carlo run's default save grid: every ``max(1, steps // SAVE_POINTS)`` steps
#: (:func:`default_save_every`).
SAVE_POINTS = 50


def default_save_every(steps: int) -> int:
    """The save-grid spacing of a run of ``steps`` Euler steps when none is given (``0`` and ``T`` are
    always saved): about :data:`SAVE_POINTS` points. The one home of the rule (engine, its size
    check, the benchmark and the reproduce command take it here)."""
    return max(1, int(steps) // SAVE_POINTS)


def solver_steps(steps=None, scenario=None) -> int:
    """Steps of a mean field solve: ``steps``, else ``scenario.solver['steps']``, else :data:`SOLVER_STEPS`."""
    return _pick(steps, None if scenario is None else scenario.solver.get("steps"), SOLVER_STEPS)


def simulation_steps(steps=None, scenario=None) -> int:
    """Steps of a Monte Carlo run: ``steps``, else ``scenario.run['steps']``, else :data:`SIMULATION_STEPS`."""
    return _pick(steps, None if scenario is None else scenario.run.get("steps"), SIMULATION_STEPS)


def _pick(given, from_scenario, default) -> int:
    for value in (given, from_scenario):
        if value is not None:
            return int(value)
    return default


__all__ = ["SOLVER_STEPS", "SIMULATION_STEPS", "solver_steps", "simulation_steps", "POLICIES", "NASH_POLICIES",
           "SOLVER_METHODS",
           "BENCH_AGENTS", "BENCH_STEPS"]
