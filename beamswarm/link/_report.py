"""The optical link of one policy: Monte Carlo beside the exact Gaussian values, over time and averaged.

:func:`link_report` runs the N-agent engine and takes the exact finite-N theory at the same Euler
step from :func:`beamswarm.exact.exact_reference`, and returns a :class:`LinkReport` of six
metrics (:data:`LINK_METRICS`), each at ``T`` and averaged over ``[0, T]``: one
:class:`beamswarm.checks.Check` each, judged together (:class:`beamswarm.checks.JointTest`, Holm).

Monte Carlo over time
---------------------
One engine run (:func:`beamswarm.engine.simulate` with ``state_steps``) keeps every agent's state
at the save times ``t_s = s dt``; it is the run :func:`beamswarm.compare` makes with the same
seed and sizes, so the checks at ``T`` are those of ``compare(..., tau=, snr_db=)`` (the same
numbers: :func:`link_metric_checks` is their one home). Per-replicate values (agents of a
replicate share the common noise) give the standard errors.

What "exact" means
------------------
The exact expectation of the Monte Carlo estimator: the Euler moments at the run's ``dt`` read at
the save times, and time averages by the trapezoid rule on the same save grid for both sides.
Each exact value carries the error bound of its quadrature (``abserr``); the time averages carry
the trapezoid of the bounds.

How each check is made
----------------------
The power factor and the outage indicator at ``T`` have an exact variance (pairs of agents in
closed form, :func:`beamswarm.link.replicate_law`); the others use the replicates' sample variance
against Student's t. Every check is first judged testable or not from the exact shape of the law
of one agent's (or pair's) value (:mod:`beamswarm.checks`): a power factor of 1e-16 carried by
rare events near the beam, or an outage probability of 1 - 1e-16, is "not testable at R = ...;
needs R >= ...", neither a pass nor a rejection. A time average is testable where every save
time's value is (the most demanding save time decides). At a time where the tracking errors are
deterministic (``t = 0`` with a deterministic start) the two sides are compared to rounding.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from ..checks import (DEFAULT_ALPHA, JointTest, JointVerdict, UnitLaw, check_level, family_level, mean_check,
                      rounding_tolerance)
from ..errors import ModelError, SolverError
from ..exact import exact_reference
from ..policy import resolve_policy
from ..stats import normal_approximation_samples
from ..tables import LongTable
from ._estimate import mean_path_estimate
from ._law import theta_law
from ._metrics import exact_outage, outage_threshold, time_average
from ._moments import replicate_law
from ._pair import link_up_probability, pair_law, pair_power_factor
from ._transmission import ook_bit_error_rate, shannon_capacity, snr_from_db, transmission_metrics

#: The metrics of a link report (per agent, or per pair of the complete graph).
LINK_METRICS = ("power", "outage", "ber", "capacity", "link_up", "pair_power")
#: What each metric is, for output.
METRIC_DESCRIPTIONS = {
    "power": "E h, h = exp(-2|theta|^2/div^2)",
    "outage": "P(h < tau)",
    "ber": "E Q(h sqrt(snr)), OOK",
    "capacity": "E log2(1 + snr h^2) [bit/use]",
    "link_up": "P(both directions of a pair >= tau)",
    "pair_power": "E h^(k<-j) h^(j<-k), round trip",
}
#: Roundings between a deterministic state and one link metric of it, on either side (``C x``, the
#: square, the exponential, ``erfc`` or ``log1p``: each within a few ulps): the bound of
#: :func:`beamswarm.checks.rounding_tolerance` for a zero-variance metric.
METRIC_OPERATIONS = 64
#: Save times of a link report unless given (0 and T included).
TIME_POINTS = 11


def save_steps_of(steps: int, time_points: int) -> np.ndarray:
    """``time_points`` step indices spread evenly over ``0 .. steps`` (``0`` and ``steps`` included);
    at most ``steps + 1`` of them (every step)."""
    if not 2 <= time_points:
        raise ModelError(f"time_points: expected at least 2 (0 and T), got {time_points!r}")
    if time_points > steps + 1:
        raise ModelError(f"time_points = {time_points}: a grid of {steps} steps has at most steps + 1 = {steps + 1} "
                         f"save times", field="time_points")
    return np.unique(np.rint(np.linspace(0, steps, time_points)).astype(np.int64))


def check_link_size(model, *, n_agents, replicates, steps, time_points) -> None:
    """Refuse (:class:`~beamswarm.errors.SizeError`) a link report whose arrays would not fit in memory:
    every agent's state at the save times and the per-agent metrics computed from them
    (``R S N (n + p + 6)`` values), and one replicate's injected increments at least
    (``K N (q + n)``)."""
    from .. import budget

    N, R, K, S = int(n_agents), int(replicates), int(steps), int(time_points)
    p = model.C.shape[0]
    states = "n_agents" if N > R else "replicates"     # the larger of the two factors is named
    budget.check("the link report", {states: 8 * R * S * N * (model.n + p + 6),
                                     "steps": 8 * K * N * (max(model.q, 1) + model.n)},
                 {"n_agents": N, "replicates": R, "steps": K})


def monte_carlo_states(model, policy, *, n_agents, replicates, steps, save_steps, rng=None, threads=None):
    """Every agent's state at the save steps, from one engine run (``state_steps``).

    Parameters
    ----------
    model : LQModel
    policy : str or AffinePolicy
    n_agents, replicates, steps : int
    save_steps : array_like of int
        Increasing step indices in ``0 .. steps``.
    rng : None, int, numpy.random.SeedSequence or numpy.random.Generator
        Seed of the run (the engine's streams: the same numbers as :func:`beamswarm.compare`'s run).
    threads : int

    Returns
    -------
    times : ndarray (S,)
    states : ndarray (R, S, N, n)
    seed : int
    """
    from ..engine import simulate

    res = simulate(model, resolve_policy(model, policy), n_agents=int(n_agents), replicates=int(replicates),
                   steps=int(steps), rng=rng, threads=threads, state_steps=np.asarray(save_steps, dtype=np.int64))
    return res.state_times, res.states, res.seed


def monte_carlo_link_metrics(model, states, *, tau, snr) -> dict[str, np.ndarray]:
    """Per-replicate values of :data:`LINK_METRICS` at each save time, ``(R, S)`` each (without
    ``snr``, the bit-error rate and the capacity are left out).

    Per-agent averages over the ``N`` agents of a replicate; the pair metrics average over all
    ``N(N-1)/2`` pairs of the complete graph: with ``U`` agents up,
    ``link_up = U(U-1)/(N(N-1))``, and ``pair_power = ((sum h)^2 - sum h^2)/(N(N-1))``.
    """
    theta = np.asarray(states, dtype=float) @ np.asarray(model.C, dtype=float).T
    qv = np.sum(theta * theta, axis=-1)
    N = qv.shape[-1]
    c = outage_threshold(model.divergence, tau)
    h = np.exp(-model.power_rate * qv)
    U = np.sum(qv <= c, axis=-1).astype(float)
    H = np.sum(h, axis=-1)
    out = {
        "power": np.mean(h, axis=-1),
        "outage": np.mean(qv > c, axis=-1),
        "link_up": U * (U - 1.0) / (N * (N - 1.0)),
        "pair_power": (H * H - np.sum(h * h, axis=-1)) / (N * (N - 1.0)),
    }
    if snr is not None:
        out["ber"] = np.mean(ook_bit_error_rate(h, snr), axis=-1)
        out["capacity"] = np.mean(shannon_capacity(h, snr), axis=-1)
    return out


def _pair_types(n_agents):
    """The two kinds of pairs of the complete graph and their shares: with agent 0, and without."""
    N = n_agents
    if N < 3:
        return [((0, 1), 1.0)]
    return [((0, 1), 2.0 / N), ((1, 2), 1.0 - 2.0 / N)]


def exact_link_metric_paths(model, exact, *, index, tau, snr, epsabs=1e-11, metrics=LINK_METRICS):
    """Exact :data:`LINK_METRICS` (or the ``metrics`` asked for) at the times ``exact.times[index]``:
    ``(values, abserr, methods)``.

    Per-agent metrics average agent 0's and the others' laws with weights ``1/N`` and
    ``1 - 1/N``; pair metrics average the pairs with and without agent 0 with weights ``2/N``
    and ``1 - 2/N`` (each computed once when the two laws coincide, i.e. without a deviator).

    Raises
    ------
    SolverError
        If a quadrature does not converge.
    """
    law = theta_law(model, exact)
    want = set(metrics)
    pairs = ([(pair_law(model, exact, ij), w) for ij, w in _pair_types(exact.n_agents)]
             if want & {"link_up", "pair_power"} else [])
    div = model.divergence
    idx = np.asarray(index, dtype=np.int64)
    vals = {m: np.empty(idx.size) for m in LINK_METRICS}
    errs = {m: np.zeros(idx.size) for m in LINK_METRICS}
    methods = {}
    for s, i in enumerate(idx):
        vals["power"][s] = exact.attenuation[i]
        out = exact_outage(law, divergence=div, tau=tau, index=i, epsabs=1e-12)
        if not out.success:
            raise SolverError(f"outage at t = {out.time:g}: {out.message}")
        vals["outage"][s], errs["outage"][s] = out.probability, out.abserr
        methods["outage"] = out.method
        if not want & {"ber", "capacity", "link_up", "pair_power"}:
            continue
        comps = law.components(i)
        same = law.exchangeable(i)
        got = []
        for k, (w, m, S) in enumerate(comps if want & {"ber", "capacity"} else ()):
            got.append(got[0] if (k and same) else transmission_metrics(m, S, divergence=div, snr=snr))
        for name, j in (("ber", 0), ("capacity", 1)) if got else ():
            vals[name][s] = sum(w * g[j].value for (w, _, _), g in zip(comps, got))
            errs[name][s] = sum(w * g[j].abserr for (w, _, _), g in zip(comps, got))
            bad = [g[j].message for g in got if not g[j].success]
            if bad:
                raise SolverError(f"{name} at t = {law.times[i]:g}: {'; '.join(bad)}")
            methods[name] = got[-1][j].method
        ups, pps = [], []
        for k, (pl, w) in enumerate(pairs):
            m, S = pl.mean[i], pl.cov[i]
            if k and np.allclose(m, pairs[0][0].mean[i], rtol=1e-13, atol=0) and np.allclose(
                    S, pairs[0][0].cov[i], rtol=1e-12, atol=1e-15 * max(1.0, float(np.max(np.abs(S))))):
                ups.append(ups[0])
                pps.append(pps[0])
                continue
            up = link_up_probability(m, S, divergence=div, tau=tau, epsabs=epsabs)
            if not up.success:
                raise SolverError(f"link-up probability at t = {law.times[i]:g}: {up.message}")
            ups.append(up)
            pps.append(pair_power_factor(m, S, div))
        if pairs:
            vals["link_up"][s] = sum(w * u.probability for (_, w), u in zip(pairs, ups))
            errs["link_up"][s] = sum(w * u.abserr for (_, w), u in zip(pairs, ups))
            methods["link_up"] = ups[-1].method
            vals["pair_power"][s] = sum(w * v for (_, w), v in zip(pairs, pps))
    methods.update(power="closed form", pair_power="closed form")
    return ({m: vals[m] for m in metrics}, {m: errs[m] for m in metrics},
            {m: methods[m] for m in metrics if m in methods})


def _metric_rounding(rounding, scale):
    """The tolerance of a zero-variance metric: its own roundings, plus the run's (a deterministic model)."""
    own = rounding_tolerance(scale, operations=METRIC_OPERATIONS)
    return own if rounding is None else own + rounding(scale)


def _average_law(laws, per_rep, weights, values_avg):
    """The shape of a time average ``A = sum_s w_s V_s`` of per-replicate values; None when every save
    time is deterministic.

    The exact law of ``A`` needs the covariances of an agent's state across times, which the exact
    theory does not give; two estimates of its skewness and excess kurtosis are taken and the more
    demanding one is used:

    * the replicates' own (debiased) moments of ``A`` (:mod:`beamswarm.checks`);
    * the save times' exact shapes, combined as for independent parts: with ``V_s`` averaging
      ``n_s = Var f / Var V_s`` effective units (skewness ``g_s / sqrt(n_s)``, excess kurtosis
      ``k_s / n_s``) and its share ``c_s = w_s sd(V_s) / sd(A)`` of the average's spread,
      ``g_A = sum_s c_s^3 g_s / sqrt(n_s)`` and ``k_A = sum_s c_s^4 k_s / n_s`` (the third and fourth
      cumulants add over independent parts). A heavy tail at one time counts as far as that time
      carries the average's variance: the power factor of 1e-36 at ``T`` does not, an outage
      probability near 1/2 over most of the horizon does.

    Neither is a bound (the save times are neither independent nor one variable); the calibration
    over seeds (docs/testing.md) is what stands behind the rule. Returns the law of one unit per replicate.
    """
    from ..checks import _sample_shape

    if all(law.deterministic for law in laws):
        return None
    sd_a = float(np.std(values_avg, ddof=1)) if values_avg.size > 1 else 0.0
    g_sum, k_sum, resolved = 0.0, 0.0, False
    for s, law in enumerate(laws):
        if law.deterministic or not law.unit.variance > 0:
            continue
        var_v = law.variance if law.variance is not None else float(np.var(per_rep[:, s], ddof=1))
        if not var_v > 0:
            continue
        resolved = True
        u = law.unit
        n = min(max(u.variance / var_v, 1.0), float(u.units))
        share = min(1.0, weights[s] * math.sqrt(var_v) / sd_a) if sd_a > 0 else 1.0
        g_sum += share ** 3 * abs(u.skewness) / math.sqrt(n)
        k_sum += share ** 4 * abs(u.excess_kurtosis) / n
    if not (resolved and sd_a > 0):     # random, but no variance resolved: not testable (mean_check says why)
        return UnitLaw(variance=0.0, skewness=math.inf, excess_kurtosis=math.inf,
                       source="the save times' laws, none with a resolved variance")
    g_s, k_s = _sample_shape(np.asarray(values_avg, dtype=float))
    parts = UnitLaw(variance=sd_a ** 2, skewness=g_sum, excess_kurtosis=k_sum, source="exact laws of the save times")
    own = UnitLaw(variance=sd_a ** 2, skewness=g_s, excess_kurtosis=k_s, source="sample of the time averages")
    need = lambda u: normal_approximation_samples(u.skewness, u.excess_kurtosis, level=1e-3,  # noqa: E731
                                                  studentized=True)
    return parts if need(parts) >= need(own) else own


def _trapezoid_weights(times):
    """``w`` with ``time_average(times, v) = sum_s w_s v_s``."""
    t = np.asarray(times, dtype=float)
    d = np.diff(t)
    w = np.zeros(t.size)
    w[:-1] += d / 2.0
    w[1:] += d / 2.0
    return w / (t[-1] - t[0])


def metric_laws(model, exact, *, index, metrics=LINK_METRICS, tau, snr_db=None) -> dict:
    """``{(metric, s): ReplicateLaw}`` at the times ``exact.times[index[s]]`` (:func:`replicate_law`):
    what :func:`link_metric_checks` needs of the exact law, computed once for many runs."""
    snr = None if snr_db is None else snr_from_db(snr_db)
    return {(m, s): replicate_law(model, exact, m, index=int(i), tau=tau, snr=snr)
            for m in metrics for s, i in enumerate(np.asarray(index, dtype=np.int64))}


def link_metric_checks(model, exact, states, *, index, times, metrics=LINK_METRICS, tau, snr_db=None,
                       level=DEFAULT_ALPHA, rounding=None, averages=False, laws=None, exact_values=None) -> list:
    """The checks of link metrics: ``<metric>_T`` at the last of the given times, and with ``averages``
    ``<metric>_avg`` (trapezoid over them), Monte Carlo from every agent's states against the exact
    Gaussian values at the run's ``dt`` (:mod:`beamswarm.checks`; module docstring).

    Parameters
    ----------
    model : LQModel
    exact : ExactCost
        The exact moments of the run (its ``dt``, complete graph).
    states : ndarray (R, S, N, n)
        Every agent's state at ``times`` (``S = 1``: at ``T`` only).
    index : array_like of int (S,)
        The indices of ``times`` in ``exact.times``.
    times : array_like (S,)
    metrics : sequence of str
        Some of :data:`LINK_METRICS` (``"ber"`` and ``"capacity"`` need ``snr_db``).
    tau, snr_db : float
    level : float
        The level each check's validity is judged at (``alpha / m`` in a family of ``m``).
    rounding : callable, optional
        ``scale -> tolerance`` of a deterministic model's run (:func:`beamswarm.exact.euler_rounding_tolerance`).
    averages : bool
    laws, exact_values : optional
        :func:`metric_laws` and ``exact_link_metric_paths(...)[:2]`` when they are already known
        (many runs of one model: they do not depend on the seed).
    """
    snr = None if snr_db is None else snr_from_db(snr_db)
    if snr is None and {"ber", "capacity"} & set(metrics):
        raise ModelError("snr_db: the bit-error rate and the capacity need an SNR")
    index = np.asarray(index, dtype=np.int64)
    per_rep = monte_carlo_link_metrics(model, np.asarray(states, dtype=float), tau=tau, snr=snr)
    if exact_values is None:
        exact_values = exact_link_metric_paths(model, exact, index=index, tau=tau, snr=snr, metrics=metrics)[:2]
    vals, errs = exact_values
    return _metric_checks(model, exact, per_rep, vals, errs, index=index, times=times, metrics=metrics, tau=tau,
                          snr=snr, level=level, rounding=rounding, averages=averages, cache=laws)


def _metric_checks(model, exact, per_rep, vals, errs, *, index, times, metrics, tau, snr, level, rounding, averages,
                   cache=None):
    """:func:`link_metric_checks` from the per-replicate values and the exact paths."""
    times = np.asarray(times, dtype=float)
    T = float(times[-1])
    out = []
    for m in metrics:
        wanted = range(len(index)) if averages else [len(index) - 1]
        laws = {s: cache[(m, s)] if cache is not None else
                replicate_law(model, exact, m, index=int(index[s]), tau=tau, snr=snr) for s in wanted}
        law = laws[len(index) - 1]
        values = per_rep[m][:, -1]
        tol = _metric_rounding(rounding, max(abs(vals[m][-1]), abs(float(np.mean(values))))) \
            if law.deterministic else None
        out.append(mean_check(f"{m}_T", values=values, exact=vals[m][-1], exact_error=errs[m][-1], time=T,
                              variance=law.variance if not law.deterministic else None, law=law.unit, level=level,
                              rounding=tol))
        if not averages:
            continue
        avg = time_average(times, per_rep[m])
        exact_avg, err_avg = time_average(times, vals[m]), time_average(times, errs[m])
        law_avg = _average_law([laws[s] for s in range(len(index))], per_rep[m], _trapezoid_weights(times), avg)
        tol = None if law_avg is not None else _metric_rounding(rounding, max(abs(exact_avg), abs(float(np.mean(avg)))))
        out.append(mean_check(f"{m}_avg", values=avg, exact=exact_avg, exact_error=err_avg, law=law_avg,
                              level=level, rounding=tol))
    return out


@dataclass(frozen=True)
class LinkReport(JointVerdict):
    """Link metrics of one policy: Monte Carlo and exact, over time and averaged (:func:`link_report`).

    Attributes
    ----------
    name, policy : str
        The model's name and the policy every agent plays.
    n_agents, replicates, steps, seed : int
    dt, divergence, tau, threshold, snr_db, snr : float
        Euler step, beam divergence, outage threshold on ``h`` and on ``|theta|^2``
        (``c = -div^2 ln(tau)/2``), the SNR at perfect alignment in dB and linear.
    times : ndarray (S,)
        The save grid.
    mc : dict of PathEstimate
        Per metric, the Monte Carlo values on the save grid with per-replicate influence.
    exact, abserr : dict of ndarray (S,)
        Per metric, the exact values and their error bounds on the save grid.
    methods : dict of str
        How each exact metric was computed.
    joint : JointTest
        ``<metric>_T`` and ``<metric>_avg`` for every metric of :data:`LINK_METRICS`, judged
        together (Holm at family level ``joint.alpha``).
    wall_time : float
    """

    name: str
    policy: str
    n_agents: int
    replicates: int
    steps: int
    seed: int
    dt: float
    divergence: float
    tau: float
    threshold: float
    snr_db: float
    snr: float
    times: np.ndarray = field(repr=False)
    mc: dict = field(repr=False)
    exact: dict = field(repr=False)
    abserr: dict = field(repr=False)
    methods: dict = field(repr=False)
    joint: JointTest = field(repr=False)
    wall_time: float = 0.0

    @property
    def metrics(self) -> tuple:
        """:data:`LINK_METRICS`, the metrics of :attr:`mc` and :attr:`exact`."""
        return LINK_METRICS

    @property
    def descriptions(self) -> dict:
        """What each metric is (:data:`METRIC_DESCRIPTIONS`)."""
        return dict(METRIC_DESCRIPTIONS)


    def to_dict(self) -> dict:
        """Plain values: the settings, one entry per check, and the verdict."""
        joint = self.joint.to_dict()
        checks = [dict(c, description=METRIC_DESCRIPTIONS[c["quantity"].rsplit("_", 1)[0]]) for c in joint["checks"]]
        return {
            "scenario": self.name, "policy": self.policy, "n_agents": self.n_agents, "replicates": self.replicates,
            "steps": self.steps, "dt": self.dt, "seed": self.seed, "divergence": self.divergence, "tau": self.tau,
            "threshold": self.threshold, "snr_db": self.snr_db, "snr": self.snr,
            "save_times": self.times.tolist(), "methods": dict(self.methods), "checks": checks,
            **{k: joint[k] for k in ("alpha", "correction", "verdict", "consistent", "tested", "not_testable",
                                     "rejected")},
            "wall_time_s": self.wall_time,
        }

    def to_pandas(self):
        """Long format (:data:`beamswarm.tables.LONG_COLUMNS`).

        Scalars per check ``<q>``, ``<q>_stderr``, ``<q>_exact``, ``<q>_abserr``, ``<q>_statistic``,
        ``<q>_p_value``; over time, per metric ``<metric>`` (Monte Carlo), ``<metric>_stderr``,
        ``<metric>_exact`` and ``<metric>_abserr`` on the save grid.
        """
        tab = LongTable()
        for c in self.checks:
            tab.scalars({c.quantity: c.estimate, f"{c.quantity}_stderr": c.stderr, f"{c.quantity}_exact": c.exact,
                         f"{c.quantity}_abserr": c.exact_error, f"{c.quantity}_statistic": c.statistic,
                         f"{c.quantity}_p_value": c.p_value})
        for m in LINK_METRICS:
            tab.series(m, self.times, self.mc[m].value)
            tab.series(f"{m}_stderr", self.times, self.mc[m].stderr)
            tab.series(f"{m}_exact", self.times, self.exact[m])
            tab.series(f"{m}_abserr", self.times, self.abserr[m])
        return tab.frame(kind="link", scenario=self.name, policy=self.policy, n_agents=self.n_agents,
                         replicates=self.replicates, steps=self.steps, seed=self.seed, tau=self.tau,
                         snr_db=self.snr_db, alpha=self.alpha)

    def plot(self, axes=None):
        """Monte Carlo (95% bars) against exact over time, one panel per metric (:func:`beamswarm.plotting.plot_link_report`)."""
        from ..plotting import plot_link_report

        return plot_link_report(self, axes)

    def summary(self) -> str:
        """Readable lines: settings, one row per check with its status, the verdict."""
        lines = [f"{self.name}: policy {self.policy}, N = {self.n_agents}, R = {self.replicates}, K = {self.steps} "
                 f"(dt = {self.dt:.3g}), seed {self.seed}",
                 f"divergence {self.divergence:g}, tau = {self.tau:g} (|theta|^2 > {self.threshold:.6g} is outage), "
                 f"snr = {self.snr_db:g} dB = {self.snr:.6g} at h = 1; time averages: trapezoid on "
                 f"{self.times.size} save times"]
        lines += self.joint.table()
        lines.append(self.joint.summary())
        lines.append("metrics: " + "; ".join(f"{m} = {METRIC_DESCRIPTIONS[m]}" for m in LINK_METRICS))
        lines.append("exact methods: " + ", ".join(f"{m} {self.methods[m]}" for m in LINK_METRICS))
        return "\n".join(lines)


def link_report(model, policy=None, *, n_agents, replicates, steps, tau, snr_db, time_points=None, rng=None,
                threads=None, alpha=DEFAULT_ALPHA) -> LinkReport:
    """Link metrics of ``policy`` on ``model``: N-agent Monte Carlo beside the exact Gaussian values.

    Parameters
    ----------
    model : LQModel
    policy : str or AffinePolicy, optional
        Default :func:`beamswarm.policy.default_policy` (the limit equilibrium).
    n_agents, replicates, steps : int
        ``N >= 2``, ``R >= 2``, Euler steps ``K``.
    tau : float
        Outage threshold on the power factor, ``0 < tau < 1``.
    snr_db : float
        Electrical SNR at perfect alignment, in dB.
    time_points : int, optional
        Save times (evenly spread steps, ``0`` and ``T`` included) for the paths and the time averages,
        at most ``steps + 1`` (default :data:`TIME_POINTS`, or every step when there are fewer).
    rng : None, int, numpy.random.SeedSequence or numpy.random.Generator
        Seed of the engine run (with the same sizes, the run of :func:`beamswarm.compare`).
    threads : int
    alpha : float
        Family-wise level of the joint test (Holm).

    Returns
    -------
    LinkReport
    """
    from ..engine import simulate
    from ..exact import run_rounding
    from ..policy import default_policy
    from ._law import require_optics

    require_optics(model)
    t0 = _time.perf_counter()
    try:
        alpha = check_level(alpha, "alpha")
    except ValueError as exc:
        raise ModelError(str(exc), field="alpha") from None
    if not 0.0 < float(tau) < 1.0:
        raise ModelError(f"tau: expected an outage threshold 0 < tau < 1 on the power factor, got {tau!r}")
    if int(replicates) < 2:
        raise ModelError(f"replicates: standard errors need at least 2, got {replicates!r}")
    snr = snr_from_db(snr_db)
    pol = resolve_policy(model, default_policy(model) if policy is None else policy)
    save = save_steps_of(int(steps), min(TIME_POINTS, int(steps) + 1) if time_points is None else int(time_points))
    check_link_size(model, n_agents=n_agents, replicates=replicates, steps=steps, time_points=save.size)
    res = simulate(model, pol, n_agents=int(n_agents), replicates=int(replicates), steps=int(steps), rng=rng,
                   threads=threads, state_steps=save)
    ref = exact_reference(model, pol, n_agents=int(n_agents), steps=int(steps), exploitability="none")
    ex = ref.discrete
    times = res.state_times
    per_rep = monte_carlo_link_metrics(model, res.states, tau=tau, snr=snr)
    vals, errs, methods = exact_link_metric_paths(model, ex, index=save, tau=tau, snr=snr)
    checks = _metric_checks(model, ex, per_rep, vals, errs, index=save, times=times, metrics=LINK_METRICS,
                            tau=float(tau), snr=snr, level=family_level(alpha, 2 * len(LINK_METRICS)),
                            rounding=run_rounding(model, [pol], steps=int(steps)), averages=True)
    mc = {m: mean_path_estimate(per_rep[m]) for m in LINK_METRICS}
    for d in (vals, errs):
        for arr in d.values():
            arr.setflags(write=False)
    return LinkReport(name=model.name, policy=pol.name, n_agents=int(n_agents), replicates=int(replicates),
                      steps=int(steps), seed=res.seed, dt=model.T / steps, divergence=float(model.divergence),
                      tau=float(tau), threshold=outage_threshold(model.divergence, tau), snr_db=float(snr_db),
                      snr=snr, times=times, mc=mc, exact=vals, abserr=errs, methods=methods,
                      joint=JointTest.of(checks, alpha), wall_time=_time.perf_counter() - t0)


__all__ = ["LINK_METRICS", "METRIC_DESCRIPTIONS", "LinkReport", "link_report", "link_metric_checks", "metric_laws",
           "monte_carlo_states", "monte_carlo_link_metrics", "exact_link_metric_paths", "save_steps_of",
           "check_link_size"]
