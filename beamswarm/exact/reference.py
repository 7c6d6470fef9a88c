"""The exact values a Monte Carlo run should match, assembled in one place.

:func:`exact_reference` gives, for a run of ``policy`` at ``N`` agents and ``steps`` Euler steps,
the exact finite-N moments and costs at the run's ``dt`` (the exact expectation of the Euler
estimator the engine computes) and in continuous time, the same at ``N = inf``, the
exploitability, agent 0's exact best response when it deviates and the chaos distance with
coupling. Every entry point that sets Monte Carlo beside exact theory (``compare``, sweeps, link
reports and studies) takes its exact values from here; :func:`beamswarm.comparison.exact_reference`
is this function.

:func:`euler_rounding_tolerance` bounds the floating-point difference between the engine's and
the exact theory's evaluation of the same deterministic Euler recursion (a model without noise),
the tolerance of a zero-variance check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from ..model.timevar import is_time_varying
from ..policy import resolve_policy

#: ``deviator=BEST_RESPONSE``: agent 0 plays its exact best response at the run's ``dt``.
BEST_RESPONSE = "best-response"
#: Largest ``N n`` for which the exploitability on a graph is computed: one ``p n``-state LQ
#: problem (``p`` the distinct eigenvalues of the weights, up to ``N``) on a vertex-transitive
#: graph (ring), one per agent otherwise, where the limit is :data:`GRAPH_EXPLOITABILITY_AGENTS_LIMIT`
#: (N = 50, n = 2: about 1.5 minutes for the 100 problems in continuous time and at dt).
GRAPH_EXPLOITABILITY_LIMIT = 1000
GRAPH_EXPLOITABILITY_AGENTS_LIMIT = 100


@dataclass(frozen=True)
class ExactReference:
    """The exact values a Monte Carlo run of ``policy`` at ``N`` agents and ``steps`` steps should match.

    Attributes
    ----------
    n_agents : int
        ``N``.
    on_graph : bool
        The agents interact on a network that is not the complete graph: ``discrete`` and
        ``continuous`` are then :class:`beamswarm.exact.GraphExactCost` (every agent's cost), else
        :class:`beamswarm.exact.ExactCost` (agent 0 and the others).
    discrete, continuous : ExactCost or GraphExactCost
        Finite-N exact moments and costs at the run's ``dt`` and in continuous time (on an
        interaction network, :class:`beamswarm.exact.GraphExactCost`: every agent's cost).
    limit_discrete, limit_continuous : ExactCost
        The same at ``N = inf`` (the policy's own mean field limit).
    exploitability, exploitability_discrete : float or None
        ``eps_N`` in continuous time and at ``dt`` (MFG policies only); on a network the
        largest over the agents.
    best_response : BestResponse or None
        Agent 0's exact best response at ``dt`` when it is the deviator.
    chaos : ndarray or None
        With coupling and no deviator: ``E|x^k_t - y^k_t|^2`` on the Euler grid
        (:func:`beamswarm.exact.exact_chaos`).
    network : dict or None
        The network's :meth:`beamswarm.network.Network.to_dict` when one was given (the complete
        graph included).
    exploitability_mean, exploitability_mean_discrete : float or None
        On a network: the exploitability's mean over the agents.
    exploitability_note : str or None
        Why the exploitability is missing on a network (too large).
    """

    n_agents: int
    on_graph: bool
    discrete: object
    continuous: object
    limit_discrete: object
    limit_continuous: object
    exploitability: float | None
    exploitability_discrete: float | None
    best_response: object | None = None
    chaos: np.ndarray | None = None
    network: dict | None = None
    exploitability_mean: float | None = None
    exploitability_mean_discrete: float | None = None
    exploitability_note: str | None = None

    @property
    def J_agent0_discrete(self) -> float:
        """Agent 0's exact cost at the run's ``dt``."""
        return float(self.discrete.J_agents[0]) if self.on_graph else self.discrete.J_agent0

    def agents_exact(self, which: str = "continuous"):
        """Every agent's exact cost (N,) in continuous time or at ``dt`` (``which="discrete"``)."""
        ex = self.continuous if which == "continuous" else self.discrete
        if self.on_graph:
            return np.asarray(ex.J_agents)
        return np.r_[ex.J_agent0, np.full(self.n_agents - 1, ex.J_others)]

    @property
    def gap(self) -> float:
        """``J^N - J^inf`` at the run's ``dt`` (what the coupled pathwise gap estimates)."""
        return self.discrete.J_population - self.limit_discrete.J_population

    @property
    def gap_continuous(self) -> float:
        return self.continuous.J_population - self.limit_continuous.J_population


#: The values of ``exploitability=`` (:func:`exact_reference`, :func:`beamswarm.compare`, the link
#: study): ``eps_N`` continuous and at ``dt``, continuous only, or not at all.
EXPLOITABILITY = ("both", "continuous", "none")


def check_exploitability(value) -> str:
    """``value`` if it is one of :data:`EXPLOITABILITY`, else a one-line :class:`ModelError`."""
    if isinstance(value, str) and value in EXPLOITABILITY:
        return value
    hint = f" ({'both' if value else 'none'!r} for {value!r})" if isinstance(value, bool) else ""
    raise ModelError(f"exploitability: expected 'both', 'continuous' or 'none'{hint}, got {value!r}")


def exact_reference(model, policy, *, n_agents, steps, deviator=None, exploitability="both", coupling=False,
                    limit=None, network=None, continuous_times=None) -> ExactReference:
    """Exact values for a run (see :class:`ExactReference`).

    ``deviator`` may be :data:`BEST_RESPONSE`; ``exploitability`` is ``"both"`` (continuous and at
    ``dt``), ``"continuous"`` or ``"none"`` (MFG policies only); ``limit`` is the pair
    ``(limit_discrete, limit_continuous)`` when the caller already has it (a sweep, for every N);
    ``network`` a :class:`beamswarm.network.Network` (or anything ``as_network`` takes);
    ``continuous_times`` the grid of the continuous-time moments (default :func:`exact_cost`'s;
    ``"euler"``: the run's Euler grid, the discrete moments' own times).
    """
    from dataclasses import replace

    from ..network import as_network
    from .deviation import best_response
    from .deviation import exploitability as eps_of
    from .chaos import exact_chaos
    from .moments import exact_cost

    check_exploitability(exploitability)

    pop = resolve_policy(model, policy, n_agents=n_agents)
    net = None if network is None else as_network(network, n_agents)
    if net is not None and not net.all_to_all:
        return _graph_reference(model, pop, net, steps=steps, deviator=deviator, exploitability=exploitability)
    if net is not None:
        plain = exact_reference(model, pop, n_agents=n_agents, steps=steps, deviator=deviator,
                                exploitability=exploitability, coupling=coupling, limit=limit)
        return replace(plain, network=net.to_dict())
    br = None
    if isinstance(deviator, str) and deviator == BEST_RESPONSE:
        br = best_response(model, pop, n_agents=n_agents, steps=steps)   # the Euler best response at this dt
        deviator = br.policy
    elif deviator is not None:
        deviator = resolve_policy(model, deviator, "deviator", n_agents=n_agents)
    eps = eps_disc = None
    if exploitability != "none" and pop.name.startswith(("mfg", "nash")):
        eps = eps_of(model, pop, n_agents=n_agents)
        if exploitability == "both":
            eps_disc = br.epsilon if br is not None else eps_of(model, pop, n_agents=n_agents, steps=steps)
    if limit is None:
        limit = (exact_cost(model, pop, n_agents=math.inf, steps=steps), exact_cost(model, pop, n_agents=math.inf))
    discrete = exact_cost(model, pop, n_agents=n_agents, deviator=deviator, steps=steps)
    grid = discrete.times if isinstance(continuous_times, str) and continuous_times == "euler" else continuous_times
    return ExactReference(
        n_agents=int(n_agents), on_graph=False,
        discrete=discrete,
        continuous=exact_cost(model, pop, n_agents=n_agents, deviator=deviator, times=grid),
        limit_discrete=limit[0], limit_continuous=limit[1],
        exploitability=eps, exploitability_discrete=eps_disc, best_response=br,
        chaos=exact_chaos(model, pop, n_agents=n_agents, steps=steps) if coupling and deviator is None else None,
    )


def _graph_reference(model, pop, net, *, steps, deviator, exploitability) -> ExactReference:
    """:func:`exact_reference` on an interaction network (not complete)."""
    from .graph import graph_exact_cost, graph_exploitability
    from .moments import exact_cost

    N = net.n_agents
    if isinstance(deviator, str) and deviator == BEST_RESPONSE:
        raise ModelError(f"deviator: '{BEST_RESPONSE}' is not available on the interaction network '{net.label}' "
                         f"(agent 0's best response feeds back on its cluster sums, not on (x, xbar); see "
                         f"beamswarm.exact.graph_best_response)")
    dev = None if deviator is None else resolve_policy(model, deviator, "deviator", n_agents=N)
    eps = eps_d = eps_mean = eps_mean_d = note = None
    if exploitability != "none" and pop.name.startswith("mfg") and dev is None and not net.symmetric:
        note = ("exploitability on the graph omitted: the graph is directed, and agent k's exact best response "
                "is solved in the modes of an undirected graph (beamswarm.exact.graph_best_response)")
    elif exploitability != "none" and pop.name.startswith("mfg") and dev is None:
        one_agent = net.kind == "ring"   # vertex-transitive: agent 0 stands for all (graph_exploitability)
        limit = GRAPH_EXPLOITABILITY_LIMIT if one_agent else GRAPH_EXPLOITABILITY_AGENTS_LIMIT
        if N * model.n <= limit:
            ec = graph_exploitability(model, pop, network=net)
            ed = graph_exploitability(model, pop, network=net, steps=steps)
            eps, eps_d, eps_mean, eps_mean_d = ec.max, ed.max, ec.mean, ed.mean
        else:
            note = (f"exploitability on the graph omitted: N n = {N * model.n} > {limit} ("
                    + ("one LQ problem of up to N n states" if one_agent else "one LQ problem of up to N n states "
                       "per agent") + ", beamswarm.exact.graph_exploitability)")
    return ExactReference(
        n_agents=N, on_graph=True,
        discrete=graph_exact_cost(model, pop, network=net, steps=steps, deviator=dev),
        continuous=graph_exact_cost(model, pop, network=net, deviator=dev),
        limit_discrete=exact_cost(model, pop, n_agents=math.inf, steps=steps),
        limit_continuous=exact_cost(model, pop, n_agents=math.inf),
        exploitability=eps, exploitability_discrete=eps_d, network=net.to_dict(), exploitability_mean=eps_mean,
        exploitability_mean_discrete=eps_mean_d, exploitability_note=note,
    )


def euler_rounding_tolerance(model, policy, *, steps: int, scale: float) -> float:
    """Rounding bound of a deterministic Euler quantity of size ``scale`` computed twice.

    The engine and the exact theory evaluate the same recursion ``z_{i+1} = z_i + dt (M_i z_i + b_i)``
    of ``z = (x, xbar)`` in different orders. Each of the ``K`` steps of dimension ``n`` with ``m``
    controls commits at most ``c = 2n + m + 2`` roundings per entry (a matrix-vector product, the
    control, the update) and the error of step ``i`` is amplified at most
    ``G = prod_i (1 + dt (|A_i - B K_i| + |Gamma_i - B L_i|))`` times (2-norms; for the costs, a
    quadratic form and a sum of ``K + 1`` stage costs, twice the state's relative error plus the
    summation's). With ``n_ops = 4 (K + 1) c`` the bound is
    :func:`beamswarm.checks.rounding_tolerance` ``(scale, operations=n_ops, growth=G)``.
    """
    from ..checks import rounding_tolerance

    pop = resolve_policy(model, policy)
    K = int(steps)
    dt = model.T / K
    times = np.arange(K) * dt
    Kg, Lg, _ = pop.sample(times)
    if is_time_varying(model):
        A, B, G = (model.coefficient(f, times) for f in ("A", "B", "Gamma"))
    else:
        A, B, G = (np.broadcast_to(getattr(model, f), (K,) + getattr(model, f).shape) for f in ("A", "B", "Gamma"))
    growth = 0.0
    for i in range(K):
        growth += math.log1p(dt * (np.linalg.norm(A[i] - B[i] @ Kg[i], 2) + np.linalg.norm(G[i] - B[i] @ Lg[i], 2)))
    ops = 4 * (K + 1) * (2 * model.n + model.m + 2)
    return rounding_tolerance(scale, operations=ops, growth=math.exp(growth))


def is_deterministic(model) -> bool:
    """No randomness at all: no own noise, no common noise, a deterministic start (every
    per-replicate value of a run is then one number, up to rounding)."""
    if is_time_varying(model) and ({"D", "D0"} & set(model.schedules)):
        return False
    return not (np.any(model.D) or (model.has_common_noise and np.any(model.D0)) or np.any(model.Sigma0))


def run_rounding(model, policies, *, steps: int, n_agents=None):
    """``scale -> tolerance`` of a zero-variance check of a run of ``policies`` (the population's
    and the deviator's: their gains bound the growth of rounding errors), or None when the model
    is random (:func:`euler_rounding_tolerance`); ``n_agents`` resolves a named N-player policy."""
    if not is_deterministic(model):
        return None
    pols = [resolve_policy(model, p, n_agents=n_agents) for p in policies]

    def tolerance(scale):
        return max(euler_rounding_tolerance(model, p, steps=steps, scale=scale) for p in pols)

    return tolerance


__all__ = ["ExactReference", "exact_reference", "euler_rounding_tolerance", "is_deterministic", "run_rounding",
           "BEST_RESPONSE",
           "GRAPH_EXPLOITABILITY_LIMIT", "GRAPH_EXPLOITABILITY_AGENTS_LIMIT"]
