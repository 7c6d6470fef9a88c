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


def z_score(estimate: float, stderr_: float, expected: float) -> float:
    """``(estimate - expected) / stderr``; NaN when the standard error is zero, NaN or infinite."""
    if not (math.isfinite(stderr_) and stderr_ > 0):
        return float("nan")
    return (estimate - expected) / stderr_


def two_sided_p(z: float) -> float:
    """``P(|Z| >= |z|)`` for a standard normal ``Z`` (NaN for NaN)."""
    from scipy.special import ndtr

    return float(2.0 * ndtr(-abs(z))) if math.isfinite(z) else float("nan")


@dataclass(frozen=True)
class PowerLawFit:
    """``y ~ c N^slope`` fitted on log-log axes by weighted least squares."""

    slope: float
    slope_stderr: float
    slope_ci: tuple
    intercept: float
    level: float
    n_points: int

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
                       intercept=float(beta[0]), level=level, n_points=int(N.size))
