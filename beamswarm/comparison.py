"""Monte Carlo beside exact theory: the comparison every check of beamswarm is made of.

:func:`compare` runs the engine and, at the same time step, the exact finite-N theory, and
returns a :class:`Comparison`: the Monte Carlo estimates, their exact values, and for each
quantity the z-score and p-value of Monte Carlo against exact.

What "exact" means here
-----------------------
``exact``
    the exact expectation of the *Euler-Maruyama estimator* the engine computes, at the run's
    ``dt`` (:func:`beamswarm.exact.exact_cost` with ``steps``): Monte Carlo is unbiased for
    it, so every z-score below has mean 0 and variance 1 up to the central limit theorem over
    replicates, whatever ``N`` and ``dt``;
``exact_continuous``
    the same finite-N system in continuous time (the ``dt -> 0`` limit of ``exact``);
``limit``
    the policy's own mean field limit ``N = inf`` (continuous time), the value the finite-N
    cost approaches; for the equilibrium policy it equals the mean field solution's ``J``.

On an interaction network (``network=``, not complete) ``exact`` and ``exact_continuous`` are
:func:`beamswarm.exact.graph_exact_cost` (every agent's ``J^k``; the cost check is their mean
over agents, and each agent's cost is checked too up to :data:`PER_AGENT_CHECKS` agents);
``limit`` stays the policy's mean field limit.

The checks (one per quantity, :class:`beamswarm.checks.Check`) are judged jointly
(:class:`beamswarm.checks.JointTest`): Holm at family level ``alpha``. Each check uses the exact
variance of its estimator where the exact law gives it (the empirical mean, ``|theta_T|^2``, the
power factor, the outage indicator: functions of the Gaussian state), else the replicates' sample
variance against Student's t; one whose normal approximation is not good enough at this ``R``
(a heavy-tailed power factor far off the beam, say) is reported as not testable with the ``R``
it needs, and a deterministic one (no noise at all) is compared to rounding
(:mod:`beamswarm.checks`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .checks import DEFAULT_ALPHA, Check, JointTest, JointVerdict, UnitLaw, check_level, family_level, mean_check
from .defaults import SAMPLER
from .errors import ModelError
from .exact import (BEST_RESPONSE, GRAPH_EXPLOITABILITY_AGENTS_LIMIT, GRAPH_EXPLOITABILITY_LIMIT, ExactReference,
                    check_exploitability, euler_rounding_tolerance, exact_reference, is_deterministic, run_rounding)
from .policy import NASH_POLICIES, POLICIES, default_policy, resolve_policy
from .tables import LongTable

#: Largest ``N`` whose agents' costs are each checked on a graph (beside their mean).
PER_AGENT_CHECKS = 100


#: Relative difference between a policy's own limit and its concept's solution value beyond
#: which they are reported as different (the two come from independent ODE solves at rtol 1e-11).
SAME_LIMIT_RTOL = 1e-7


def mean_field_value(model, policy_name: str, limit: float):
    """``J`` of the mean field solution of the policy's concept (``J_MFG`` or ``J_MFC``), and a note
    saying how the policy's own limit ``limit`` differs from it (None when they agree)."""
    from .meanfield import decoupling_solution

    concept = "mfg" if policy_name.startswith(("mfg", "nash")) else "mfc"
    J = decoupling_solution(model, concept).J
    if abs(limit - J) <= SAME_LIMIT_RTOL * max(abs(J), abs(limit)):
        return J, None
    if policy_name in NASH_POLICIES:
        return J, (f"policy '{policy_name}' is the N-player equilibrium: its gains are those of N players, so its "
                   f"own limit cost {limit:.10g} differs from J_MFG = {J:.10g} by {limit - J:.4g}, an O(1/N) "
                   f"difference (beamswarm.nash; docs/nash.md)")
    what = "mean field equilibrium" if concept == "mfg" else "social optimum"
    note = (f"policy '{policy_name}' is not the {what} of this model in the limit: its own limit cost "
            f"{limit:.10g} differs from J_{concept.upper()} = {J:.10g} by {limit - J:.4g}, a difference "
            f"that does not depend on N (it is not finite-N or dt bias and does not shrink as N grows)")
    if model.has_common_noise and not policy_name.endswith("feedback"):
        note += (f" (with common noise its deterministic offset ignores the random population mean; "
                 f"'{concept}-feedback' feeds back on the measured mean)")
    return J, note


@dataclass(frozen=True, repr=False)
class Comparison(JointVerdict):
    """A Monte Carlo run beside the exact finite-N theory (see :func:`compare`).

    Attributes
    ----------
    simulation : SimulationResult
        The Monte Carlo run.
    reference : ExactReference
        Its exact values (at the run's ``dt``, in continuous time, and in the limit).
    joint : JointTest
        The checks, one per compared quantity, judged together (Holm at family level ``alpha``).
    solution_J : float
        ``J`` of the mean field solution of the policy's concept (``J_MFG`` or ``J_MFC``), beside
        the policy's own limit ``reference.limit_continuous.J_population``.
    mean_field_note : str or None
        How the two differ, when they do (a policy that is not its concept's limit solution).
    label : str
        The policy as asked for (``"best-response"`` when agent 0 best responds).
    state_names : tuple of str
    rounding : callable or None
        ``scale -> tolerance`` of a zero-variance check of this run (a model without noise;
        :func:`beamswarm.exact.run_rounding`), None for a random run.
    tau, snr_db : float or None
        The outage threshold and the SNR of the link checks at ``T``, when they were asked for.
    """

    simulation: object
    reference: ExactReference
    joint: JointTest
    solution_J: float
    mean_field_note: str | None
    label: str
    state_names: tuple
    rounding: object = field(default=None, compare=False)
    tau: float | None = None
    snr_db: float | None = None

    # ------------------------------------------------------------------ exports
    def to_dict(self) -> dict:
        """The numbers ``beamswarm simulate --json`` prints (plain Python values)."""
        res, ref = self.simulation, self.reference
        out = {
            "n_agents": res.n_agents,
            "replicates": res.replicates,
            "steps": res.steps,
            "dt": res.dt,
            "seed": res.seed,
            "sampler": res.sampler,
            "policy": self.label,
            "population_policy": res.policy,
            "deviator": res.deviator,
            "threads": res.threads,
            "cost_mean": res.cost_mean,
            "cost_stderr": res.cost_stderr,
            "cost_mean_field": ref.limit_continuous.J_population,
            "cost_solution": self.solution_J,
            "cost_mean_field_note": self.mean_field_note,
            "cost_exact_finite_n": ref.continuous.J_population,
            "cost_exact_discrete": ref.discrete.J_population,
            "cost_agent0_mean": res.cost_agent0_mean,
            "cost_agent0_stderr": res.cost_agent0_stderr,
            "cost_agent0_exact_discrete": ref.J_agent0_discrete,
            "mean_T": np.mean(res.mean_T, axis=0),
            "theta_sq_T": res.theta_sq_mean[-1],
            "power_T": res.power_mean[-1],
            "normals": res.normals,
            "wall_time_s": res.wall_time,
            "compile_time_s": res.compile_time,
            "agent_steps_per_s": res.agent_steps_per_s,
        }
        if ref.exploitability is not None:
            out["exploitability"] = ref.exploitability
            out["exploitability_discrete"] = ref.exploitability_discrete
        if ref.network is not None:
            out["network"] = ref.network
            out["cost_exact_agents"] = ref.agents_exact("continuous")
            out["cost_exact_agents_discrete"] = ref.agents_exact("discrete")
            if res.cost_agents_mean is not None:
                out["cost_agents_mean"] = res.cost_agents_mean
                out["cost_agents_stderr"] = res.cost_agents_stderr
            if ref.exploitability_mean is not None:
                out["exploitability_mean"] = ref.exploitability_mean
                out["exploitability_mean_discrete"] = ref.exploitability_mean_discrete
            if ref.exploitability_note is not None:
                out["exploitability_note"] = ref.exploitability_note
        if res.coupling:
            gap = res.cost_gap
            out.update({
                "chaos_T": res.chaos_T,
                "cost_gap_mean": float(np.mean(gap)),
                "cost_gap_stderr": float(np.std(gap, ddof=1) / np.sqrt(gap.size)) if gap.size > 1 else None,
            })
        joint = self.joint.to_dict()
        out["alpha"] = self.alpha
        out["consistent"] = self.consistent
        out.update({k: joint[k] for k in ("verdict", "correction", "tested", "not_testable", "rejected")})
        out["checks"] = joint["checks"]
        return out

    def to_pandas(self):
        """Long format (:mod:`beamswarm.tables`): per check ``<q>``, ``<q>_stderr``, ``<q>_exact``,
        ``<q>_statistic``, ``<q>_p_value`` (NaN when not testable); over time the Monte Carlo ``mean``
        and the exact ``mean_exact``
        and ``eta`` on the save grid."""
        table = LongTable()
        for c in self.checks:
            table.scalars({c.quantity: c.estimate, f"{c.quantity}_stderr": c.stderr, f"{c.quantity}_exact": c.exact,
                           f"{c.quantity}_statistic": c.statistic, f"{c.quantity}_p_value": c.p_value},
                          component=c.component)
        table.scalars({"cost_exact_continuous": self.reference.continuous.J_population,
                       "cost_mean_field": self.reference.limit_continuous.J_population,
                       "cost_solution": self.solution_J})
        res = self.simulation
        idx = self.save_indices
        table.series("mean", res.save_times, res.mean_avg, self.state_names)
        table.series("mean_exact", res.save_times, self.reference.discrete.mean[idx], self.state_names)
        table.series("eta", res.save_times, self.reference.limit_discrete.eta[idx], self.state_names)
        return table.frame(kind="comparison", policy=self.label, n_agents=res.n_agents, replicates=res.replicates,
                           steps=res.steps, alpha=self.alpha)

    @property
    def save_indices(self) -> np.ndarray:
        """Step indices of the run's save times (where the exact grids are read)."""
        res = self.simulation
        return np.rint(res.save_times / res.dt).astype(np.int64)

    def plot(self, ax=None):
        """Empirical mean against its exact mean and eta (:func:`beamswarm.plotting.plot_comparison`)."""
        from .plotting import plot_comparison

        return plot_comparison(self, ax)

    def summary(self) -> str:
        """Readable lines: the run, the exact values beside it, and the verdict."""
        res, ref = self.simulation, self.reference
        J = ref.limit_continuous.J_population
        diff = res.cost_mean - J
        cost = self.check("cost")
        where = (f"MC is {cost.z:.2f} s.e. from it" if cost.testable and not cost.method.startswith("exact")
                 else f"cost check {cost.status}")
        concept = "MFG" if res.policy.startswith(("mfg", "nash")) else "MFC"
        lines = [res.summary(),
                 f"mean field limit  {J:.8g}  (the policy's own J^inf; J_{concept} = {self.solution_J:.8g}; "
                 f"MC - J^inf = {diff:.4g}: the O(dt) and O(1/N) bias, see exact J^N)",
                 f"exact J^N         {ref.continuous.J_population:.8g} (continuous), {ref.discrete.J_population:.8g} "
                 f"(expectation of this estimator at dt = {res.dt:.3g}; {where})"]
        if ref.on_graph:
            Jk = ref.agents_exact("continuous")
            lines.append(f"exact J^k         {Jk.min():.8g} .. {Jk.max():.8g} over the agents of {ref.network['label']} "
                         f"(continuous; J^N above is their mean)")
        if ref.exploitability is not None:
            over = " max over agents" if ref.on_graph else ""
            at_dt = "" if ref.exploitability_discrete is None else f", {ref.exploitability_discrete:.6g} (at dt)"
            lines.append(f"exploitability    {ref.exploitability:.6g} (eps_N{over}, continuous){at_dt}"
                         + (f"; mean over agents {ref.exploitability_mean:.6g}" if ref.on_graph else ""))
        if ref.exploitability_note:
            lines.append(f"note: {ref.exploitability_note}")
        for quantity, label, what in (("outage_T", "outage at T      ", f"P(h_T < {self.tau:g})" if self.tau else ""),
                                      ("ber_T", "BER at T         ",
                                       f"on-off keying at {self.snr_db:g} dB" if self.snr_db is not None else "")):
            if what:
                c = self.check(quantity)
                lines.append(f"{label} {c.estimate:.6g} +- {c.stderr:.3g} (1 s.e.), exact {c.exact:.6g}: {what}")
        lines += self.joint.table()
        lines.append(self.joint.summary())
        if self.mean_field_note:
            lines.append(f"note: {self.mean_field_note}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        res = self.simulation
        return (f"Comparison(policy={self.label!r}, n_agents={res.n_agents}, replicates={res.replicates}, "
                f"steps={res.steps}, verdict={self.joint.verdict_line!r}, alpha={self.alpha})")


def link_checks(model, res, ref: ExactReference, *, tau, snr_db=None, level=DEFAULT_ALPHA, policies=None) -> list:
    """Outage ``P(h_T < tau)`` and (with ``snr_db``) the OOK bit-error rate ``E Q(h_T sqrt(snr))`` at
    ``T``, per-agent averages of the run's final states against their exact Gaussian values: the
    link report's own checks at ``T`` (:func:`beamswarm.link.link_metric_checks`, their one home)."""
    from .link import link_metric_checks

    metrics = ("outage",) if snr_db is None else ("outage", "ber")
    return link_metric_checks(model, ref.discrete, res.final_states[:, None], index=[-1], times=[res.T],
                              metrics=metrics, tau=tau, snr_db=snr_db, level=level,
                              rounding=_rounding(model, res, ref, policies))


def _rounding(model, res, ref, policies=None):
    """``scale -> tolerance`` of a zero-variance check of this run (None when the run is random);
    ``policies`` default to the population policy named in the result."""
    return run_rounding(model, policies if policies is not None else [res.policy], steps=res.steps,
                        n_agents=res.n_agents)


def _tolerance(model, res, policies=None):
    """``scale -> tolerance`` of a quantity whose exact variance is zero (a deterministic component of a
    random run too): :func:`beamswarm.exact.euler_rounding_tolerance` for the run's policies."""
    named = policies if policies is not None else [res.policy]
    pols = [resolve_policy(model, p, n_agents=res.n_agents) for p in named]
    return lambda scale: max(euler_rounding_tolerance(model, p, steps=res.steps, scale=scale) for p in pols)


def make_checks(model, res, ref: ExactReference, *, alpha=DEFAULT_ALPHA, tau=None, snr_db=None,
                policies=None) -> JointTest:
    """The checks of a run against its exact values at the run's ``dt``, judged together.

    Always the per-agent average cost and the empirical mean at ``T`` (per component, exact
    Gaussian variance); agent 0's cost when it deviates; on a network each agent's cost
    (``cost_agent``, component the agent) up to :data:`PER_AGENT_CHECKS` agents when the run kept
    them; ``|theta_T|^2`` and the power factor at ``T`` when the model has them (exact variance on
    the complete graph, whatever ``R``); the pathwise cost gap and the chaos distance
    ``E|x_T - y_T|^2`` with coupling and no deviator; with ``tau`` (and ``snr_db``) the outage
    probability (and the bit-error rate) at ``T``. Every check is judged valid at ``alpha / m``
    (``m`` the checks of the family) and the family by Holm at ``alpha``
    (:class:`beamswarm.checks.JointTest`). ``policies`` (the population's and the deviator's)
    bound the rounding of a deterministic run (default: the population policy named in ``res``).
    """
    from .link import replicate_law

    ex = ref.discrete
    det = is_deterministic(model)       # every per-replicate value is one number (up to rounding)
    specs = [("cost", "", dict(values=res.cost, exact=ex.J_population), det)]
    if res.deviator is not None:
        specs.append(("cost_agent0", "", dict(values=res.cost_agent0, exact=ref.J_agent0_discrete), det))
    if ref.on_graph and res.cost_agents is not None and res.n_agents <= PER_AGENT_CHECKS:
        for k in range(res.n_agents):
            specs.append(("cost_agent", str(k), dict(values=res.cost_agents[:, k], exact=ex.J_agents[k]), det))
    for j, name in enumerate(res.state_names):
        var = float(ex.mean_cov[-1][j, j])
        specs.append(("mean_T", name, dict(values=res.mean_T[:, j], exact=ex.mean[-1, j], variance=var,
                                            law=UnitLaw.gaussian(var)), var == 0.0))
    R = res.replicates
    for quantity, metric, have, mean, exact, replicates in (
            ("theta_sq_T", "theta_sq", model.has_tracking_error, res.theta_sq_mean[-1], ex.theta_msq[-1],
             res.theta_sq_T_replicates),
            ("power_T", "power", model.has_power_factor, res.power_mean[-1],
             ex.attenuation_T if ref.on_graph else ex.attenuation[-1], res.power_T_replicates)):
        if not have:
            continue
        if ref.on_graph:          # no per-agent law of theta on a graph: the replicates' own variance
            specs.append((quantity, "", dict(values=replicates, exact=exact), det))
            continue
        law = replicate_law(model, ex, metric)
        specs.append((quantity, "", dict(estimate=mean, replicates=R, exact=exact, variance=law.variance,
                                         law=law.unit), law.deterministic))
    if res.coupling and res.deviator is None:
        specs.append(("cost_gap", "", dict(values=res.cost_gap, exact=ref.gap), det))
        if ref.chaos is not None:
            specs.append(("chaos_T", "", dict(values=res.chaos_T_replicates, exact=ref.chaos[-1]), det))
    m = len(specs) + (0 if tau is None else (1 if snr_db is None else 2))
    level = family_level(alpha, m)
    tolerance = _tolerance(model, res, policies)
    checks = []
    for quantity, component, kw, zero_variance in specs:
        tol = None
        if zero_variance:
            tol = tolerance(max(abs(kw["exact"]), abs(float(np.mean(kw["values"])) if "values" in kw
                                                        else abs(kw["estimate"]))))
        checks.append(mean_check(quantity, component=component, time=res.T if quantity.endswith("_T") else math.nan,
                                 level=level, rounding=tol, **kw))
    if tau is not None:
        checks += link_checks(model, res, ref, tau=tau, snr_db=snr_db, level=level, policies=policies)
    return JointTest.of(checks, alpha)


def compare(model, policy=None, *, n_agents, replicates, steps=None, rng=None, deviator=None, coupling=False,
            threads=None, alpha=DEFAULT_ALPHA, save_every=None, progress=False, tau=None, snr_db=None, network=None,
            exploitability="both", sampler=SAMPLER) -> Comparison:
    """Run the Monte Carlo engine and set it beside the exact finite-N theory.

    Parameters
    ----------
    model : LQModel
    policy : str or AffinePolicy, optional
        What every agent plays (a name from :data:`beamswarm.policy.POLICIES` or an affine
        feedback); default :func:`default_policy`, the limit equilibrium (``mfg-feedback`` under
        common noise, ``mfg`` otherwise).
    n_agents, replicates : int
        ``N >= 2`` agents, ``R >= 2`` independent replicates (standard errors need two).
    steps : int, optional
        Euler steps (default :data:`beamswarm.defaults.SIMULATION_STEPS`).
    rng : None, int, numpy.random.SeedSequence or numpy.random.Generator
        Seed of the run (:func:`beamswarm.seeding.resolve_seed`); the integer seed used is in ``simulation.seed``.
    deviator : str or AffinePolicy, optional
        Agent 0's policy; ``"best-response"`` is its exact best response at the run's ``dt``.
    coupling : bool
        Also run each agent's mean field twin (chaos and the pathwise gap, checked against
        the exact gap).
    threads : int, optional
        Engine threads (default :data:`beamswarm.defaults.THREADS`: every CPU; the numbers do not
        depend on it).
    alpha : float
        Family-wise level of the joint test (Holm over the checks).
    save_every : int, optional
        Save-grid spacing in steps (the engine's default).
    progress : bool
        Progress bar of the engine (on a terminal).
    tau, snr_db : float, optional
        Link metrics at ``T`` among the checks: the outage probability ``P(h_T < tau)`` and, with
        ``snr_db``, the on-off keying bit-error rate (the run keeps its final states for them, so
        ``replicates * n_agents`` must stay small).
    network : Network, NetworkSpec, adjacency or networkx graph, optional
        The interaction graph (drawn at ``n_agents``), passed to the engine and to the exact
        theory (:func:`beamswarm.exact.graph_exact_cost` when it is not complete); ``coupling``
        and ``deviator="best-response"`` need the complete graph.
    exploitability : {"both", "continuous", "none"}
        The exploitability of MFG policies in continuous time and at ``dt`` (default), in
        continuous time only, or not at all (:data:`beamswarm.exact.EXPLOITABILITY`, as in
        :func:`beamswarm.exact.exact_reference`; on a network: every agent's, when
        ``N n <= GRAPH_EXPLOITABILITY_LIMIT``).
    sampler : {"lanes", "sfc64"}
        The engine's normal sampler (:func:`beamswarm.engine.simulate`).

    Returns
    -------
    Comparison
    """
    from .defaults import simulation_steps
    from .engine import check_size, simulate

    try:
        alpha = check_level(alpha, "alpha")
    except ValueError as exc:
        raise ModelError(str(exc), field="alpha") from None
    check_exploitability(exploitability)
    if isinstance(replicates, int) and not isinstance(replicates, bool) and replicates < 2:
        raise ModelError(f"replicates: a comparison needs at least 2 replicates (standard errors), got {replicates}")
    if tau is not None:
        from .link import require_optics

        require_optics(model)
        if not 0.0 < float(tau) < 1.0:
            raise ModelError(f"tau: expected an outage threshold in (0, 1), got {tau!r}")
    elif snr_db is not None:
        raise ModelError("snr_db: the bit-error rate is checked with an outage threshold tau; give tau too")
    steps = simulation_steps(steps)
    check_size(model, n_agents=n_agents, replicates=replicates, steps=steps, coupling=coupling, threads=threads,
               save_every=save_every)
    pop = resolve_policy(model, default_policy(model) if policy is None else policy, n_agents=n_agents)
    label = BEST_RESPONSE if isinstance(deviator, str) and deviator == BEST_RESPONSE else pop.name
    net = None
    if network is not None:
        from .network import as_network

        net = as_network(network, n_agents)
        if coupling and not net.all_to_all:
            raise ModelError(f"coupling: the mean field twins are not available on the interaction network "
                             f"'{net.label}'; compare with coupling=False, or network=None")
        if not net.all_to_all and isinstance(policy, str) and policy in NASH_POLICIES:
            raise ModelError(f"policy: '{policy}' is the Nash equilibrium of the complete graph; on the interaction "
                             f"network '{net.label}' it is not one (beamswarm.nash.nash_equilibrium(..., "
                             f"method='dense') solves the network's own)", field="policy")
        if tau is not None and not net.all_to_all:
            raise ModelError(f"tau: the link checks need the complete graph's exact law of theta, not the "
                             f"interaction network '{net.label}'")
    def reference():
        return exact_reference(model, pop, n_agents=n_agents, steps=steps, deviator=deviator, network=net,
                               exploitability=exploitability, coupling=coupling)

    # On the complete graph the Monte Carlo first, so that a run that blows up fails in seconds and
    # not after the exact theory (a stiff model's takes minutes). The exact theory first for the
    # best response (it is the deviator's policy) and on a network (whose refusals come from it).
    ref = reference() if label == BEST_RESPONSE or (net is not None and not net.all_to_all) else None
    dev = ref.best_response.policy if ref is not None and ref.best_response is not None else deviator
    res = simulate(model, pop, n_agents=n_agents, replicates=replicates, steps=steps, rng=rng, threads=threads,
                   coupling=coupling, deviator=dev, progress=progress, save_every=save_every, network=net,
                   return_final_states=tau is not None, sampler=sampler)
    if ref is None:
        ref = reference()
    J, note = (mean_field_value(model, pop.name, ref.limit_continuous.J_population) if pop.name in POLICIES + NASH_POLICIES
               else (float("nan"), None))
    policies = [pop] + ([] if dev is None else [resolve_policy(model, dev, "deviator", n_agents=n_agents)])
    joint = make_checks(model, res, ref, alpha=alpha, tau=None if tau is None else float(tau), snr_db=snr_db,
                        policies=policies)
    return Comparison(simulation=res, reference=ref, joint=joint, solution_J=J, mean_field_note=note, label=label,
                      state_names=tuple(model.state_names),
                      rounding=run_rounding(model, policies, steps=steps, n_agents=n_agents),
                      tau=None if tau is None else float(tau), snr_db=None if snr_db is None else float(snr_db))


__all__ = ["compare", "Comparison", "Check", "JointTest", "ExactReference", "exact_reference", "mean_field_value",
           "default_policy", "link_checks", "make_checks", "is_deterministic", "DEFAULT_ALPHA", "BEST_RESPONSE",
           "PER_AGENT_CHECKS", "GRAPH_EXPLOITABILITY_LIMIT", "GRAPH_EXPLOITABILITY_AGENTS_LIMIT"]
