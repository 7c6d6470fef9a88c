"""Tests of a null, multiple testing and binomial bounds: the plain functions behind the assertions.

Everything here returns numbers (statistics, p-values, verdict arrays); nothing raises on a
rejection. :mod:`beamswarm.testing._assertions` turns them into assertions with messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..checks import JointTest, check_level, holm_adjusted, rounding_tolerance, statistic_check
from ..stats import stderr, two_sided_test, z_quantile

#: Relative eigenvalue cut below which a direction of a covariance counts as degenerate.
RANK_RTOL = 1e-10


# --------------------------------------------------------------------------- one null
def z_test(samples, expected) -> tuple:
    """Two-sided test of ``E X = expected`` from iid replicates, with the sample standard error.

    ``t = (mean(x) - expected) / (std(x, ddof=1) / sqrt(R))`` against Student's t with ``R - 1``
    degrees of freedom (exact for Gaussian replicates; the same numbers as a t-method
    :class:`beamswarm.checks.Check`, which also judges whether the law is close enough to that).
    Returns ``(t, p)``; NaN for a zero standard error.
    """
    v = np.asarray(samples, dtype=float)
    return two_sided_test(float(np.mean(v)), stderr(v), float(expected), dof=v.size - 1)


def z_test_known_variance(samples, expected, variance) -> tuple:
    """Two-sided z-test of ``E X = expected`` when ``Var X = variance`` is known exactly.

    ``z = (mean(x) - expected) / sqrt(variance / R)``. Returns ``(z, p)``.
    """
    v = np.asarray(samples, dtype=float)
    return two_sided_test(float(np.mean(v)), math.sqrt(float(variance) / v.size), float(expected))


def chi2_mean_test(samples, mu, Sigma) -> tuple:
    """Exact test of ``E x = mu`` for iid Gaussian rows ``x ~ N(mu, Sigma)``, ``Sigma`` known.

    .. math::  \\chi^2 = R\\,(\\bar x - \\mu)' \\Sigma^+ (\\bar x - \\mu) \\sim \\chi^2_{\\mathrm{rank}\\,\\Sigma}

    on the range of ``Sigma`` (directions with eigenvalue below ``RANK_RTOL * max(1, max
    eigenvalue)`` are dropped; a difference along them is not tested). Returns ``(chi2, p)``;
    the degrees of freedom are :func:`covariance_rank` ``(Sigma)``.
    """
    from scipy import stats

    samples = np.asarray(samples, dtype=float)
    R = samples.shape[0]
    lam, V = np.linalg.eigh(np.asarray(Sigma, dtype=float))
    keep = lam > RANK_RTOL * max(1.0, lam.max())
    d = (samples.mean(axis=0) - np.asarray(mu, dtype=float)) @ V[:, keep]
    chi = R * float(np.sum(d ** 2 / lam[keep]))
    return chi, float(stats.chi2.sf(chi, keep.sum()))


def covariance_rank(Sigma) -> int:
    """The degrees of freedom :func:`chi2_mean_test` uses for ``Sigma``."""
    lam = np.linalg.eigvalsh(np.asarray(Sigma, dtype=float))
    return int(np.sum(lam > RANK_RTOL * max(1.0, lam.max())))


# --------------------------------------------------------------------------- many nulls
# holm and holm_adjusted live in beamswarm.checks (every family of the project is judged there).


def family_p_value(p_values) -> float:
    """``min(1, m min p)`` over the ``m`` finite p-values: the Holm (and Bonferroni) p-value of
    "every null holds"; NaN when none is finite."""
    adj = holm_adjusted(p_values)
    return float(np.nanmin(adj)) if np.any(np.isfinite(adj)) else float("nan")


# --------------------------------------------------------------------------- rates of rejection
def binomial_count_interval(trials: int, rate: float, level: float) -> tuple:
    """The central ``level`` interval ``[lo, hi]`` of a Binomial(``trials``, ``rate``) count:
    ``P(K < lo) <= (1 - level)/2`` and ``P(K > hi) <= (1 - level)/2``."""
    from scipy import stats

    _check_level(level, "level")
    tail = (1.0 - level) / 2.0
    lo, hi = stats.binom.ppf([tail, 1.0 - tail], int(trials), float(rate))
    return int(lo), int(hi)


@dataclass(frozen=True)
class RejectionRate:
    """How often a test of level ``alpha`` rejected over ``trials`` independent seeds.

    Attributes
    ----------
    rejections, trials : int
    alpha : float
        The test's nominal level.
    level : float
        Level of the one-sided exact binomial test of ``H0: P(reject) <= alpha``.
    p_value : float
        Its p-value, ``P(Binomial(trials, alpha) >= rejections)``.
    lower_bound : float
        The one-sided ``1 - level`` Clopper-Pearson lower confidence bound of the rate;
        ``lower_bound > alpha`` exactly when ``p_value < level``.
    """

    rejections: int
    trials: int
    alpha: float
    level: float
    p_value: float
    lower_bound: float

    @property
    def rate(self) -> float:
        return self.rejections / self.trials if self.trials else float("nan")

    @property
    def exceeds_alpha(self) -> bool:
        """The rate is significantly above ``alpha`` (the test is anti-conservative)."""
        return self.p_value < self.level


def rejection_rate(rejections: int, trials: int, alpha: float, *, level: float = 0.01) -> RejectionRate:
    """One-sided exact binomial test that a test of level ``alpha`` rejects no more often than
    ``alpha`` (:class:`RejectionRate`). A conservative test (rate below ``alpha``) passes."""
    from scipy import stats

    _check_level(alpha, "alpha")
    _check_level(level, "level")
    rejections, trials = int(rejections), int(trials)
    if trials < 1 or not 0 <= rejections <= trials:
        raise ValueError(f"rejection_rate: expected 0 <= rejections <= trials, trials >= 1; "
                         f"got {rejections} of {trials}")
    res = stats.binomtest(rejections, trials, alpha, alternative="greater")
    lo = float(res.proportion_ci(confidence_level=1.0 - level, method="exact").low)
    return RejectionRate(rejections=rejections, trials=trials, alpha=float(alpha), level=float(level),
                         p_value=float(res.pvalue), lower_bound=lo)


def power_two_sided_z(shift: float, alpha: float) -> float:
    """Power of the two-sided z-test at level ``alpha`` against a mean shift of ``shift``
    standard errors: ``P(|Z + shift| > z_crit)``, ``z_crit = z_{1 - alpha/2}``."""
    from scipy.special import ndtr

    zc = z_quantile(1.0 - alpha)
    return float(ndtr(shift - zc) + ndtr(-shift - zc))


# --------------------------------------------------------------------------- what the results carry
def consistency_p_values(comparison) -> dict:
    """``{check label: p-value}`` of every Monte Carlo quantity of a
    :class:`beamswarm.comparison.Comparison` against its exact value at the run's ``dt``
    (NaN: the check is not testable)."""
    return {c.label: float(c.p_value) for c in comparison.checks}


def mean_tests(comparison, *, alpha=None) -> JointTest:
    """Per save time ``t``, the exact test of ``H0_t: E xbar_t = mu_t``, all times judged together.

    ``xbar_t`` is the empirical mean over agents, ``mu_t`` its exact expectation under the
    Euler scheme at the run's ``dt`` (the reference's ``discrete.mean``), ``Sigma_t`` its exact
    covariance. The per-replicate means are iid Gaussian (linear dynamics, Gaussian noise and
    start), so ``chi2_t = R (mean_t - mu_t)' Sigma_t^+ (mean_t - mu_t) ~ chi2(rank Sigma_t)``
    exactly under ``H0_t`` (:func:`chi2_mean_test`), at any ``R``. Where ``Sigma_t = 0`` (a
    deterministic mean, e.g. ``t = 0``) the two are compared to rounding: the statistic is
    ``max |mean - mu|`` against the rounding of the mean over ``N`` agents (plus that of the run
    itself for a model without noise). The times are the run's save grid when it kept
    per-replicate paths (``simulation.mean_paths``), else ``T`` alone (``mean_T``).

    Returns the :class:`beamswarm.checks.JointTest` (Holm at ``alpha``, default the comparison's):
    one check ``"mean"`` per time, ``statistic`` the chi-square, ``estimate`` ``|mean_t - mu_t|``
    (largest component), ``exact`` 0.
    """
    res, ref = comparison.simulation, comparison.reference
    alpha = comparison.alpha if alpha is None else check_level(alpha, "alpha")
    idx = comparison.save_indices
    if res.mean_paths is not None:
        paths, times, idx = res.mean_paths, res.save_times, idx
    else:
        paths, times, idx = res.mean_T[:, None, :], res.save_times[-1:], idx[-1:]
    mu, cov = ref.discrete.mean[idx], ref.discrete.mean_cov[idx]
    level = alpha / max(1, len(idx))
    rounding = getattr(comparison, "rounding", None)
    checks = []
    for s in range(len(idx)):
        dof = covariance_rank(cov[s])
        mean = paths[:, s, :].mean(axis=0)
        dev = float(np.max(np.abs(mean - mu[s])))
        if dof == 0:
            scale = float(np.max(np.abs(mu[s])))
            tol = rounding_tolerance(scale, operations=res.n_agents + res.replicates + 2) + (
                rounding(scale) if rounding is not None else 0.0)
            stat = float(np.max(np.abs(paths[:, s, :] - mu[s])))
            p = 1.0 if stat <= tol else 0.0
            method = "exact comparison (deterministic)"
            note = f"zero covariance: max |mean - exact| {stat:.3g}, rounding {tol:.3g}"
        else:
            stat, p = chi2_mean_test(paths[:, s, :], mu[s], cov[s])
            method, note = f"chi-square, {dof} dof, exact covariance", ""
        checks.append(statistic_check("mean", time=float(times[s]), statistic=stat, p_value=p, method=method,
                                      estimate=dev, exact=0.0, replicates=paths.shape[0], level=level, note=note))
    return JointTest.of(checks, alpha)


def mean_tracks_eta_p_values(comparison) -> dict:
    """``{save time: p-value}`` of :func:`mean_tests` (combine them with :func:`holm`)."""
    return {c.time: float(c.p_value) for c in mean_tests(comparison).checks}


def _fit_of(result):
    fit = getattr(result, "gap_fit", result)
    if fit is None:
        raise ValueError("gap fit: fewer than 3 N with a gap resolved from zero at the sweep's level; "
                         "run more replicates or more N")
    return fit


def slope_quantile(fit, level: float) -> float:
    """Two-sided ``level`` quantile of the law a :class:`beamswarm.stats.PowerLawFit` uses for its
    slope: normal for a weighted fit (known standard errors), Student t with ``n - 2`` degrees
    of freedom otherwise (the fit's ``law``)."""
    from scipy.special import stdtrit

    if _normal_law(fit):
        return z_quantile(level)
    return float(stdtrit(fit.n_points - 2, 0.5 + level / 2.0))


def _normal_law(fit) -> bool:
    return fit.law == "normal"


def gap_rate_p_value(result, order: float = -1.0) -> float:
    """Two-sided p-value of ``H0: slope = order`` for the gap fit ``|gap| ~ c N^slope``.

    ``result`` is a :class:`beamswarm.sweeps.SweepResult` (its ``gap_fit``) or a
    :class:`beamswarm.stats.PowerLawFit`. With ``t = (slope - order) / se(slope)``, the p-value
    is ``P(|T| >= |t|)`` under the fit's law (:func:`slope_quantile`); the fit's ``1 - alpha``
    interval covers ``order`` exactly when ``p >= alpha``.
    """
    from scipy.special import ndtr, stdtr

    fit = _fit_of(result)
    t = (fit.slope - float(order)) / fit.slope_stderr
    if _normal_law(fit):
        return float(2.0 * ndtr(-abs(t)))
    return float(2.0 * stdtr(fit.n_points - 2, -abs(t)))


def _check_level(value, name):
    check_level(value, name)
