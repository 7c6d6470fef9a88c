"""Assertions for statistical tests: each at an explicit level, each failure message with the
statistic, its p-value, the seed and the one command that reproduces the run."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from ._commands import reproduce_command, sweep_command
from ._pvalues import (_check_level, _fit_of, family_p_value, gap_rate_p_value, holm, holm_adjusted, mean_tests,
                       slope_quantile)

#: Name of the correction every assertion uses over its family of checks.
CORRECTION = "Holm"


def _record(record, p_value, name, alpha):
    if record is not None:
        record(p_value, name=name, alpha=alpha)


def _run_line(res, label) -> str:
    return (f"seed {res.seed} (policy {label}, N = {res.n_agents}, R = {res.replicates}, K = {res.steps}"
            f"{', coupling' if res.coupling else ''})")


def assert_consistent(comparison, *, alpha: float, scenario=None, record=None) -> None:
    """Assert that every Monte Carlo quantity of ``comparison`` agrees with its exact value at
    the run's ``dt``, jointly at family level ``alpha``.

    The checks are the comparison's two-sided z-tests (``p_i`` of :func:`consistency_p_values`);
    they are combined with Holm's step-down procedure: with ``p_(1) <= ... <= p_(m)``, ``H_(k)``
    is rejected when ``p_(j) < alpha / (m - j + 1)`` for every ``j <= k``. A correct engine and
    exact theory fail this assertion with probability at most ``alpha`` (up to the CLT over
    replicates). The verdict equals Bonferroni's (both reject when ``p_(1) < alpha/m``); Holm
    in addition names every check it rejects, with the same family-wise guarantee.

    Parameters
    ----------
    comparison : Comparison
        From :func:`beamswarm.compare`.
    alpha : float
        Family-wise level, in (0, 1).
    scenario : str, path or Scenario, optional
        The scenario file the model came from: the failure message then gives the
        ``beamswarm simulate`` command, else the Python :func:`beamswarm.compare` call.
    record : callable, optional
        ``record(p_value, name=..., alpha=...)``, e.g. the plugin's ``beamswarm_record``
        fixture; receives the family p-value ``min(1, m min p)`` before the verdict.

    Raises
    ------
    AssertionError
        When Holm rejects any check; the message lists every check (estimate, standard error,
        exact value, z, p, Holm threshold), the seed and the reproducing command.
    """
    _check_level(alpha, "alpha")
    checks = comparison.checks
    p = np.array([c.p_value for c in checks], dtype=float)
    if not np.any(np.isfinite(p)):
        raise ValueError("assert_consistent: no check has a standard error (nothing to test)")
    family = family_p_value(p)
    _record(record, family, "consistency", alpha)
    rejected = holm(p, alpha)
    if not rejected.any():
        return
    m = int(np.sum(np.isfinite(p)))
    adjusted = holm_adjusted(p)
    lines = [f"Monte Carlo inconsistent with exact theory at family level alpha = {alpha:g} ({CORRECTION} over "
             f"{m} checks): family p = {family:.3g}"]
    width = max(len(c.label) for c in checks)
    for c, rej, adj in zip(checks, rejected, adjusted):
        mark = "REJECTED" if rej else ("untested" if not math.isfinite(c.p_value) else "ok")
        lines.append(f"  {c.label:<{width}}  estimate {c.estimate:.8g} +- {c.stderr:.3g}, exact {c.exact:.8g}: "
                     f"z = {c.z:.3f}, p = {c.p_value:.3g} (Holm-adjusted {adj:.3g})  {mark}")
    lines.append(_run_line(comparison.simulation, comparison.label))
    lines.append(f"reproduce: {reproduce_command(comparison, scenario=scenario, alpha=alpha)}")
    raise AssertionError("\n".join(lines))


def assert_mean_tracks_eta(comparison, *, alpha: float, scenario=None, record=None) -> None:
    """Assert that the empirical mean follows its exact value at every save time, at family
    level ``alpha``.

    The null tested is ``H0: E xbar_t = mu_t`` for every save time ``t`` jointly, where
    ``xbar_t`` is the empirical mean over agents and ``mu_t`` its exact expectation under the
    run's Euler scheme (``mu_t = eta_t``, the mean field limit, whenever no agent deviates:
    every agent's affine feedback averages to eta's recursion; with a deviator ``mu_t - eta_t
    = O(1/N)`` and the message shows it). Per time, the exact chi-square test of
    :func:`mean_tests` on the per-replicate means (``simulation.mean_paths``, or ``mean_T``
    alone when the run did not keep paths); the times are combined by Holm, valid under their
    (strong) dependence.

    Parameters are those of :func:`assert_consistent`; ``record`` receives the family p-value
    of the times.
    """
    _check_level(alpha, "alpha")
    t = mean_tests(comparison)
    family = family_p_value(t.p_values)
    _record(record, family, "mean tracks eta", alpha)
    rejected = holm(t.p_values, alpha)
    if not rejected.any():
        return
    adjusted = holm_adjusted(t.p_values)
    worst = int(np.nanargmin(t.p_values))
    lines = [f"empirical mean off its exact value at family level alpha = {alpha:g} ({CORRECTION} over "
             f"{t.times.size} save times, exact chi-square per time, R = {t.replicates}): family p = {family:.3g}",
             f"  rejected at t = {', '.join(f'{s:.4g}' for s in t.times[rejected])}"]
    for s in np.flatnonzero(rejected)[:5].tolist() + ([] if rejected[worst] else [worst]):
        lines.append(f"  t = {t.times[s]:.4g}: chi2 = {t.statistics[s]:.4g} on {t.dof[s]} dof, p = {t.p_values[s]:.3g} "
                     f"(Holm-adjusted {adjusted[s]:.3g}); mean {np.array2string(t.mean[s], precision=6)} vs exact "
                     f"{np.array2string(t.exact[s], precision=6)}")
    lines.append(f"  max |exact mean - eta| over the save times = {float(np.max(np.abs(t.exact - t.eta))):.3g}")
    lines.append(_run_line(comparison.simulation, comparison.label))
    lines.append(f"reproduce: {reproduce_command(comparison, scenario=scenario, alpha=alpha)}")
    raise AssertionError("\n".join(lines))


def assert_gap_rate(sweep_result, order: float = -1.0, *, alpha: float, scenario=None, record=None) -> None:
    """Assert that the gap ``J^N - J^inf`` of an N-sweep falls like ``N^order``.

    Passes when the ``1 - alpha`` confidence interval of the slope of the weighted log-log fit
    ``|gap| ~ c N^slope`` (``sweep_result.gap_fit``) covers ``order``, i.e. when the two-sided
    p-value of ``H0: slope = order`` (:func:`gap_rate_p_value`) is at least ``alpha``. Fails
    too when the sweep resolves the gap from zero at fewer than 3 N (no fit).
    """
    _check_level(alpha, "alpha")
    plan = sweep_result.plan
    where = (f"seed {plan.seed} (policy {plan.policy}, N = {list(plan.agents)}, R = {plan.replicates}, "
             f"K = {plan.steps})")
    reproduce = f"reproduce: {sweep_command(sweep_result, scenario=scenario)}"
    try:
        fit = _fit_of(sweep_result)
    except ValueError as exc:
        raise AssertionError(f"gap rate untestable: {exc}\n{where}\n{reproduce}") from None
    p = gap_rate_p_value(fit, order)
    _record(record, p, "gap rate", alpha)
    if p >= alpha:
        return
    q = slope_quantile(fit, 1.0 - alpha)
    lo, hi = fit.slope - q * fit.slope_stderr, fit.slope + q * fit.slope_stderr
    raise AssertionError(
        f"gap rate: slope {fit.slope:.4f} +- {fit.slope_stderr:.3g} (1 s.e., {fit.n_points} N), "
        f"{1 - alpha:.4g} interval [{lo:.4f}, {hi:.4f}] misses order {order:g}: "
        f"t = {(fit.slope - order) / fit.slope_stderr:.3f}, p = {p:.3g} < alpha = {alpha:g}\n{where}\n{reproduce}")


def assert_exploitability_below(model, policy, n_agents, eps: float, *, steps=None) -> None:
    """Assert that the exact exploitability ``eps_N`` of ``policy`` is at most ``eps``.

    ``eps_N = J^N_0(policy) - min_{u^0} J^N_0(u^0, policy)`` is agent 0's exact gain from its
    best response (:func:`beamswarm.exploitability`; continuous time, or the Euler scheme at
    ``steps``). No Monte Carlo: no seed, no level. ``n_agents`` is one N or several.
    """
    from ..exact import exploitability
    from ..policy import resolve_policy

    eps = float(eps)
    if not (math.isfinite(eps) and eps >= 0.0):
        raise ValueError(f"eps: expected a finite bound >= 0, got {eps!r}")
    agents = [int(n) for n in n_agents] if isinstance(n_agents, Iterable) else [int(n_agents)]
    pol = resolve_policy(model, policy)
    name = repr(policy) if isinstance(policy, str) else "policy"
    scheme = "continuous time" if steps is None else f"Euler, K = {int(steps)}"
    bad = []
    for N in agents:
        value = exploitability(model, pol, n_agents=N, steps=steps)
        if not value <= eps:
            bad.append((N, value))
    if bad:
        lines = [f"exploitability above {eps:.6g} (exact, {scheme}; no Monte Carlo, no seed) for policy {pol.name}:"]
        lines += [f"  N = {N}: eps_N = {v:.6g} ({v / eps if eps else math.inf:.3g} x the bound)" for N, v in bad]
        extra = "" if steps is None else f", steps={int(steps)}"
        lines.append(f"reproduce: beamswarm.exploitability(model, {name}, n_agents={bad[0][0]}{extra})")
        raise AssertionError("\n".join(lines))
