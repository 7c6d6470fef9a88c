"""Statistics shared by comparisons, sweeps and tests: standard errors, z-scores and p-values,
normal quantiles, power-law fits with confidence intervals."""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np


def z_quantile(level: float) -> float:
    """Two-sided standard normal quantile: ``z`` with ``P(|Z| <= z) = level``."""
    from scipy.special import ndtri

    return float(ndtri(0.5 + level / 2.0))


def stderr(values) -> float:
    """Standard error of the mean of independent replicates: ``std(v, ddof=1) / sqrt(R)`` (NaN if R < 2)."""
    values = np.asarray(values, dtype=float)
    if values.size < 2:
        return float("nan")
    return float(np.std(values, ddof=1) / np.sqrt(values.size))


def two_sided_test(estimate: float, stderr_: float, exact: float, *, dof: float | None = None) -> tuple:
    """The one z (or t) statistic and two-sided p-value of beamswarm: ``(z, p)``.

    ``z = (estimate - exact) / stderr`` and ``p = P(|Z| >= |z|)`` with ``Z`` standard normal, or
    Student's t with ``dof`` degrees of freedom when the standard error was estimated from the
    same sample (``dof = R - 1``). NaN for both when the standard error is zero, NaN or infinite.
    """
    from scipy.special import ndtr, stdtr

    if not (math.isfinite(stderr_) and stderr_ > 0):
        return float("nan"), float("nan")
    z = (float(estimate) - float(exact)) / stderr_
    if not math.isfinite(z):
        return z, (0.0 if math.isinf(z) else float("nan"))
    p = 2.0 * ndtr(-abs(z)) if dof is None else 2.0 * stdtr(float(dof), -abs(z))
    return float(z), float(p)


#: Largest relative error of a check's tail probability (at its own level) allowed to the first
#: Edgeworth correction of its normal or Student-t law (:func:`normal_approximation_samples`).
TAIL_TOLERANCE = 0.25


def normal_approximation_samples(skewness: float, excess_kurtosis: float, *, level: float, studentized: bool,
                                 tolerance: float = TAIL_TOLERANCE) -> float:
    """How many independent samples a mean needs before its two-sided test at ``level`` is valid.

    For the mean of ``n`` iid values with skewness ``g`` and excess kurtosis ``k``, the two-sided
    tail at ``c = z_{1 - level/2}`` has the Edgeworth expansion (Hall, *The Bootstrap and Edgeworth
    Expansion*, 1992, sections 2.2 and 2.6); the ``n^{-1/2}`` terms cancel between the two tails:

    * known variance, ``Z = (mean - mu) sqrt(n) / sigma``:

      .. math::  P(|Z| > c) = \\text{level} + \\frac{2\\varphi(c)}{n}
                 \\Big[\\frac{k}{24}\\mathrm{He}_3(c) + \\frac{g^2}{72}\\mathrm{He}_5(c)\\Big] + o(n^{-1});

    * sample variance, ``T`` against Student's t with ``n - 1`` degrees of freedom (the part a
      normal sample would have is the t law itself):

      .. math::  P(|T| > c) = P(|t_{n-1}| > c) + \\frac{2\\varphi(c)\\,c}{n}
                 \\Big[\\frac{g^2}{18}(c^4 + 2c^2 - 3) - \\frac{k}{12}(c^2 - 3)\\Big] + o(n^{-1}).

    The returned ``n`` makes the bracket's size, each term taken with its absolute value, at most
    ``tolerance * level``: the tail probability is then within ``(1 +- tolerance) level``. A
    Gaussian estimator (``g = k = 0``) needs no sample beyond the first; an infinite or NaN moment
    needs infinitely many.
    """
    from scipy.special import ndtri

    g2, k = float(skewness) ** 2, abs(float(excess_kurtosis))
    if not (math.isfinite(g2) and math.isfinite(k)):
        return math.inf
    c = float(ndtri(1.0 - level / 2.0))
    phi = math.exp(-0.5 * c * c) / math.sqrt(2.0 * math.pi)
    if studentized:
        bracket = c * (g2 * abs(c ** 4 + 2 * c * c - 3) / 18.0 + k * abs(c * c - 3) / 12.0)
    else:
        bracket = k * abs(c ** 3 - 3 * c) / 24.0 + g2 * abs(c ** 5 - 10 * c ** 3 + 15 * c) / 72.0
    return 2.0 * phi * bracket / (tolerance * level)


@dataclass(frozen=True)
class PowerLawFit:
    """``y ~ c N^slope`` fitted on log-log axes by weighted least squares.

    ``law`` is the law of ``(slope - true slope) / slope_stderr`` its interval uses: ``"normal"``
    for a weighted fit (known standard errors), ``"t"`` (Student, ``n_points - 2`` degrees of
    freedom) for an ordinary one."""

    slope: float
    slope_stderr: float
    slope_ci: tuple
    intercept: float
    level: float
    n_points: int
    law: str

    def predict(self, N):
        return np.exp(self.intercept) * np.asarray(N, dtype=float) ** self.slope


def fit_power_law(N, y, y_stderr=None, *, level: float = 0.95) -> PowerLawFit:
    """Fit ``log|y| = a + slope log N``.

    With standard errors of ``y`` the points are weighted by ``1/se(log|y|)^2`` (delta
    method, ``se(log|y|) = se(y)/|y|``) and the slope's standard error comes from those
    weights; without, ordinary least squares with the residual variance. The interval uses
    Student's t with ``n - 2`` degrees of freedom (normal when weights are known).
    """
    N = np.asarray(N, dtype=float)
    y = np.abs(np.asarray(y, dtype=float))
    if N.size < 3:
        raise ValueError("fit_power_law: need at least 3 points")
    X = np.column_stack([np.ones_like(N), np.log(N)])
    ly = np.log(y)
    if y_stderr is not None:
        se = np.asarray(y_stderr, dtype=float) / y
        w = 1.0 / se**2
        XtW = X.T * w
        cov = np.linalg.inv(XtW @ X)
        beta = cov @ (XtW @ ly)
        q = z_quantile(level)
    else:
        beta, res, *_ = np.linalg.lstsq(X, ly, rcond=None)
        dof = N.size - 2
        s2 = float(np.sum((ly - X @ beta) ** 2) / dof)
        cov = s2 * np.linalg.inv(X.T @ X)
        from scipy.special import stdtrit

        q = float(stdtrit(dof, 0.5 + level / 2.0))
    slope, slope_se = float(beta[1]), float(np.sqrt(cov[1, 1]))
    return PowerLawFit(slope=slope, slope_stderr=slope_se, slope_ci=(slope - q * slope_se, slope + q * slope_se),
                       intercept=float(beta[0]), level=level, n_points=int(N.size),
                       law="normal" if y_stderr is not None else "t")
