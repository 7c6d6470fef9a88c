"""Small statistics used by sweeps: normal quantiles, power-law fits with confidence intervals."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats


def z_quantile(level: float) -> float:
    """Two-sided standard normal quantile: ``z`` with ``P(|Z| <= z) = level``."""
    return float(stats.norm.ppf(0.5 + level / 2.0))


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
        q = float(stats.t.ppf(0.5 + level / 2.0, dof))
    slope, slope_se = float(beta[1]), float(np.sqrt(cov[1, 1]))
    return PowerLawFit(slope=slope, slope_stderr=slope_se, slope_ci=(slope - q * slope_se, slope + q * slope_se),
                       intercept=float(beta[0]), level=level, n_points=int(N.size))
