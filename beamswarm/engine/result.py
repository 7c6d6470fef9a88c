"""The result of a Monte Carlo run, and concatenation of batches."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import SimulationError
from ..stats import stderr


def grid_sums(mean_paths, theta_sq_paths, power_paths, chaos_paths):
    """Sums over replicates of the save-grid statistics (one fixed summation order).

    Returns ``(sum of xbar, sum of xbar xbar', sum of mean |theta|^2, sum of mean power,
    sum of chaos or None)``.
    """
    mean_sum = np.sum(mean_paths, axis=0)
    outer_sum = np.einsum("rsi,rsj->sij", mean_paths, mean_paths)
    chaos_sum = None if chaos_paths is None else np.sum(chaos_paths, axis=0)
    return mean_sum, outer_sum, np.sum(theta_sq_paths, axis=0), np.sum(power_paths, axis=0), chaos_sum


@dataclass(frozen=True, repr=False)
class SimulationResult:
    """Statistics of an N-agent Euler-Maruyama Monte Carlo run.

    Per-replicate arrays have a leading axis of length ``replicates`` (global replicate indices
    ``replicate_offset .. replicate_offset + replicates - 1``). Save-grid arrays are on
    ``save_times`` (every ``save_every`` steps, with ``0`` and ``T``). "Per-agent average"
    means ``(1/N) sum_k``; "mean" over replicates is the plain average.

    Attributes
    ----------
    cost : ndarray (R,)
        Per-agent average realized cost of each replicate, ``(1/N) sum_k J^k`` with the
        left-point rule ``sum_i c(t_i) dt`` plus the terminal cost.
    cost_agent0 : ndarray (R,)
        Agent 0's realized cost (the deviator when one is given).
    mean_T : ndarray (R, n)
        Empirical mean over agents at ``T``, per replicate.
    mean_avg, mean_second : ndarray (S, n), (S, n, n)
        Replicate averages of the empirical mean ``xbar_t`` and of ``xbar_t xbar_t'``.
    output_map : ndarray (p, n)
        The model's ``C``.
    theta_mean, theta_sq_mean : ndarray (S, p), (S,)
        Tracking error ``theta = C x`` averaged over agents and replicates, and the average of
        ``|theta|^2``.
    power_mean : ndarray (S,)
        Attenuation factor ``exp(-2|theta|^2/divergence^2)`` averaged over agents and replicates.
    mean_paths, theta_sq_paths, power_paths : ndarray or None
        The same per replicate, ``(R, S, n)``, ``(R, S)``, ``(R, S)``; ``None`` when
        ``R * S`` was too large to keep (then only the averages exist).
    twin_cost, twin_cost_agent0 : ndarray (R,) or None
        With ``coupling``: the mean field twins' per-agent average cost and agent 0's twin's
        cost; ``cost - twin_cost`` is the pathwise cost gap.
    chaos_T_replicates, chaos, chaos_paths : ndarray or None
        With ``coupling``: ``(1/N) sum_k |x^k - y^k|^2`` at ``T`` per replicate, its replicate
        average on the save grid, and per replicate on the save grid.
    limit_paths : ndarray (R, S, n) or None
        With ``coupling``: the mean field limit mean ``m`` the twins see, per replicate on the
        save grid (random under common noise: it is stepped with the replicate's ``dW^0``).
    final_states, final_twin_states : ndarray (R, N, n) or None
        Only with ``return_final_states=True``.
    network : dict or None
        On an interaction graph (not complete): the network's
        :meth:`beamswarm.network.Network.to_dict`; None on the complete graph.
    cost_agents : ndarray (R, N) or None
        On a graph: every agent's realized cost per replicate (None when ``R N`` was too large
        to keep, then only its mean and standard error exist).
    cost_agents_mean, cost_agents_stderr : ndarray (N,) or None
        On a graph: every agent's replicate-average cost and its standard error (agents differ on
        an irregular graph; the exact theory's ``J_agents``).
    normals : int
        Standard normals drawn (0 with injected noise).
    seed : int or None
        The integer seed of the run (``None`` with injected noise).
    sampler : str or None
        The normal sampler of the random streams (``"lanes"`` or ``"sfc64"``,
        :mod:`beamswarm.engine._normal`); None with injected noise.
    theta_sq_T_replicates, power_T_replicates : ndarray (R,) or None
        Per replicate at ``T``: the agent averages of ``|theta|^2`` and of the power factor (kept
        whatever ``R``, unlike the save-grid paths).
    states, state_times : ndarray (R, S, N, n), (S,) or None
        Every agent's state at the steps asked for with ``state_steps``, and their times.
    wall_time, agent_steps_per_s : float
        Wall-clock seconds of the run, and ``N * R * steps / wall_time`` (neither counts the first
        call's compile, see ``compile_time``).
    """

    policy: str
    deviator: str | None
    n_agents: int
    replicates: int
    replicate_offset: int
    steps: int
    dt: float
    T: float
    save_every: int
    seed: int | None
    threads: int
    coupling: bool
    state_names: tuple
    output_map: np.ndarray
    save_times: np.ndarray
    cost: np.ndarray
    cost_agent0: np.ndarray
    mean_T: np.ndarray
    mean_avg: np.ndarray
    mean_second: np.ndarray
    theta_mean: np.ndarray
    theta_sq_mean: np.ndarray
    power_mean: np.ndarray
    mean_paths: np.ndarray | None
    theta_sq_paths: np.ndarray | None
    power_paths: np.ndarray | None
    twin_cost: np.ndarray | None
    twin_cost_agent0: np.ndarray | None
    chaos_T_replicates: np.ndarray | None
    chaos: np.ndarray | None
    chaos_paths: np.ndarray | None
    limit_paths: np.ndarray | None
    final_states: np.ndarray | None
    final_twin_states: np.ndarray | None
    normals: int
    wall_time: float
    agent_steps_per_s: float
    network: dict | None = None
    #: seconds of each kind's first call in this process (compile, or load from numba's cache),
    #: ``{kind: s}`` (:mod:`beamswarm.engine._warm`); not part of ``wall_time``
    compile_times: dict = field(default_factory=dict)
    cost_agents: np.ndarray | None = None
    cost_agents_mean: np.ndarray | None = None
    cost_agents_stderr: np.ndarray | None = None
    sampler: str | None = None
    theta_sq_T_replicates: np.ndarray | None = None
    power_T_replicates: np.ndarray | None = None
    states: np.ndarray | None = None
    state_times: np.ndarray | None = None

    # ------------------------------------------------------------------ summaries
    @property
    def compile_time(self) -> float:
        """Seconds of this run's first calls (compile, or load from numba's cache), apart from ``wall_time``."""
        return float(sum(self.compile_times.values()))

    @property
    def cost_mean(self) -> float:
        """Monte Carlo estimate of the per-agent expected cost."""
        return float(np.mean(self.cost))

    @property
    def cost_stderr(self) -> float:
        """Standard error of :attr:`cost_mean`: ``std(cost, ddof=1) / sqrt(R)`` (NaN if R = 1)."""
        return stderr(self.cost)

    @property
    def cost_agent0_mean(self) -> float:
        return float(np.mean(self.cost_agent0))

    @property
    def cost_agent0_stderr(self) -> float:
        return stderr(self.cost_agent0)

    @property
    def cost_gap(self) -> np.ndarray | None:
        """Pathwise ``cost - twin_cost`` per replicate (``None`` without coupling)."""
        return None if self.twin_cost is None else self.cost - self.twin_cost

    @property
    def chaos_T(self) -> float | None:
        """``E|x_T^k - y_T^k|^2`` averaged over agents and replicates (``None`` without coupling)."""
        return None if self.chaos_T_replicates is None else float(np.mean(self.chaos_T_replicates))

    @property
    def agent_steps(self) -> int:
        return self.n_agents * self.replicates * self.steps

    def to_pandas(self):
        """Long format (:mod:`beamswarm.tables`): save-grid averages over replicates (``mean``,
        ``theta``, ``theta_sq``, ``power``, ``chaos``) with ``replicate`` missing; per-replicate
        values (``cost``, ``cost_agent0``, ``mean_T``, ``twin_cost``, ``chaos_T``) at ``time = T``."""
        from ..tables import LongTable, output_names

        t = LongTable()
        times = self.save_times
        t.series("mean", times, self.mean_avg, self.state_names)
        t.series("theta", times, self.theta_mean, output_names(self.theta_mean.shape[1]))
        t.series("theta_sq", times, self.theta_sq_mean)
        t.series("power", times, self.power_mean)
        if self.chaos is not None:
            t.series("chaos", times, self.chaos)
        off = self.replicate_offset
        t.per_replicate("cost", self.cost, time=self.T, offset=off)
        t.per_replicate("cost_agent0", self.cost_agent0, time=self.T, offset=off)
        t.per_replicate("mean_T", self.mean_T, time=self.T, components=self.state_names, offset=off)
        if self.twin_cost is not None:
            t.per_replicate("twin_cost", self.twin_cost, time=self.T, offset=off)
            t.per_replicate("chaos_T", self.chaos_T_replicates, time=self.T, offset=off)
        if self.cost_agents_mean is not None:
            agents = tuple(str(k) for k in range(self.n_agents))
            t.series("cost_agent", [self.T], self.cost_agents_mean[None, :], agents)
            t.series("cost_agent_stderr", [self.T], self.cost_agents_stderr[None, :], agents)
        return t.frame(kind="simulation", policy=self.policy, deviator=self.deviator, n_agents=self.n_agents,
                       replicates=self.replicates, steps=self.steps, seed=self.seed)

    def plot(self, ax=None):
        """The empirical mean over time with its spread (:func:`beamswarm.plotting.plot_simulation`)."""
        from ..plotting import plot_simulation

        return plot_simulation(self, ax)

    def summary(self) -> str:
        """A few readable lines."""
        lines = [
            f"policy {self.policy}" + (f" (agent 0 deviates: {self.deviator})" if self.deviator else ""),
            f"N = {self.n_agents} agents, R = {self.replicates} replicates, K = {self.steps} steps "
            f"(dt = {self.dt:.4g}), seed {self.seed}",
            f"cost per agent    {self.cost_mean:.6g} +- {self.cost_stderr:.3g} (1 s.e.)",
        ]
        if self.deviator:
            lines.append(f"cost of agent 0   {self.cost_agent0_mean:.6g} +- {self.cost_agent0_stderr:.3g}")
        if self.network is not None:
            J = self.cost_agents_mean
            lines.append(f"network           {self.network['label']} (mean degree {self.network['mean_degree']:.4g}); "
                         f"agents' mean costs {J.min():.6g} .. {J.max():.6g}")
        mean_T = np.mean(self.mean_T, axis=0)
        lines.append("mean at T         " + ", ".join(f"{k}={v:.6g}" for k, v in zip(self.state_names, mean_T)))
        if not np.isnan(self.power_mean[-1]):
            lines.append(f"power factor at T {self.power_mean[-1]:.6g}")
        if self.twin_cost is not None:
            lines.append(f"chaos at T        {self.chaos_T:.6g}  (E|x_T - twin_T|^2)")
            gap = self.cost_gap
            lines.append(f"cost - twin cost  {np.mean(gap):.6g} +- {stderr(gap):.3g}")
        lines.append(f"{self.agent_steps_per_s:.4g} agent-steps/s on {self.threads} thread(s), "
                     f"{self.wall_time:.3g} s")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"SimulationResult(policy={self.policy!r}, n_agents={self.n_agents}, replicates={self.replicates}, "
                f"steps={self.steps}, cost_mean={self.cost_mean:.6g}, cost_stderr={self.cost_stderr:.3g}, "
                f"seed={self.seed})")


_SAME = ("policy", "deviator", "n_agents", "steps", "dt", "T", "save_every", "seed", "coupling", "state_names",
         "output_map", "network", "sampler", "state_times")
_PER_REPLICATE = ("cost", "cost_agent0", "mean_T", "mean_paths", "theta_sq_paths", "power_paths", "twin_cost",
                  "twin_cost_agent0", "chaos_T_replicates", "chaos_paths", "limit_paths", "final_states",
                  "final_twin_states", "cost_agents", "theta_sq_T_replicates", "power_T_replicates", "states")


def _agent_moments(results, total):
    """``(mean, stderr)`` of every agent's cost over the joined batches: from the per-replicate
    costs when every batch kept them, else pooled from each batch's mean and standard error."""
    if results[0].cost_agents_mean is None:
        return None, None
    parts = [r.cost_agents for r in results]
    if all(p is not None for p in parts):
        J = np.concatenate(parts, axis=0)
        se = J.std(axis=0, ddof=1) / np.sqrt(total) if total > 1 else np.full(J.shape[1], np.nan)
        return J.mean(axis=0), se
    s1 = sum(r.replicates * r.cost_agents_mean for r in results)
    s2 = sum((r.replicates - 1) * (np.nan_to_num(r.cost_agents_stderr) ** 2 * r.replicates)
             + r.replicates * r.cost_agents_mean ** 2 for r in results)
    mean = s1 / total
    var = np.maximum(s2 - total * mean ** 2, 0.0) / (total - 1) if total > 1 else np.full(mean.shape, np.nan)
    return mean, np.sqrt(var / total)


def concat_results(results) -> SimulationResult:
    """Join batches of one run (same model, policy, sizes and seed; consecutive replicates).

    Per-replicate arrays are concatenated, so a run of ``R`` replicates equals, bitwise, the
    concatenation of runs over ``[0, R/2)`` and ``[R/2, R)`` (``replicate_offset=R/2``).
    The replicate averages are recomputed from the per-replicate paths when every batch kept
    them (then they are bitwise equal too), else combined as weighted averages.
    """
    results = list(results)
    if not results:
        raise SimulationError("concat_results: expected at least one result")
    first = results[0]
    offset = first.replicate_offset
    for res in results:
        for name in _SAME:
            a, b = getattr(first, name), getattr(res, name)
            if not np.array_equal(a, b) if isinstance(a, np.ndarray) else a != b:
                raise SimulationError(f"concat_results: field '{name}' differs between batches ({a!r} vs {b!r})")
        if not np.array_equal(res.save_times, first.save_times):
            raise SimulationError("concat_results: field 'save_times' differs between batches")
        if res.replicate_offset != offset:
            raise SimulationError(
                f"concat_results: field 'replicate_offset': expected consecutive batches, batch starting at "
                f"{res.replicate_offset} follows replicates up to {offset - 1}"
            )
        offset += res.replicates
    total = sum(r.replicates for r in results)
    changes = {}
    for name in _PER_REPLICATE:
        parts = [getattr(r, name) for r in results]
        changes[name] = None if any(p is None for p in parts) else np.concatenate(parts, axis=0)
    if changes["mean_paths"] is not None:
        chaos_paths = changes["chaos_paths"]
        ms, os_, ts, ps, cs = grid_sums(changes["mean_paths"], changes["theta_sq_paths"], changes["power_paths"],
                                        chaos_paths)
        mean_avg, mean_second, theta_sq_mean, power_mean = ms / total, os_ / total, ts / total, ps / total
        chaos = None if cs is None else cs / total
    else:
        def weighted(name):
            parts = [getattr(r, name) for r in results]
            if any(p is None for p in parts):
                return None
            return sum(p * r.replicates for p, r in zip(parts, results)) / total

        mean_avg, mean_second = weighted("mean_avg"), weighted("mean_second")
        theta_sq_mean, power_mean, chaos = weighted("theta_sq_mean"), weighted("power_mean"), weighted("chaos")
    agents_mean, agents_se = _agent_moments(results, total)
    wall = sum(r.wall_time for r in results)
    return replace(
        first,
        replicates=total,
        threads=max(r.threads for r in results),
        mean_avg=mean_avg,
        mean_second=mean_second,
        theta_mean=mean_avg @ first.output_map.T,
        theta_sq_mean=theta_sq_mean,
        power_mean=power_mean,
        chaos=chaos,
        normals=sum(r.normals for r in results),
        cost_agents_mean=agents_mean,
        cost_agents_stderr=agents_se,
        wall_time=wall,
        agent_steps_per_s=first.n_agents * total * first.steps / wall if wall > 0 else float("inf"),
        **changes,
    )


__all__ = ["SimulationResult", "concat_results", "grid_sums"]
