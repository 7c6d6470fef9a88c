"""Exact tail probability of the squared norm of a Gaussian vector (Imhof's method).

For ``theta ~ N(mu, Sigma)`` in ``R^p`` with ``Sigma = V diag(lambda) V'``, the coordinates
``b = V' theta`` are independent ``N(V'mu, lambda_j)``, so

.. math::

    |\\theta|^2 = \\sum_{\\lambda_j > 0} \\lambda_j (z_j + \\delta_j)^2 + c_0,\\qquad
    \\delta_j = (V'\\mu)_j / \\sqrt{\\lambda_j},\\quad
    c_0 = \\sum_{\\lambda_j = 0} (V'\\mu)_j^2,

a weighted sum of noncentral chi-square variables plus a constant. Imhof (1961,
Biometrika 48, 419-426) inverts its characteristic function:

.. math::

    P(|\\theta|^2 > x) = \\frac12 + \\frac1\\pi \\int_0^\\infty
        \\frac{\\sin\\beta(u)}{u\\,\\gamma(u)}\\,du,

    \\beta(u) = \\tfrac12 \\sum_j \\Big[\\arctan(\\lambda_j u)
        + \\frac{\\delta_j^2 \\lambda_j u}{1 + \\lambda_j^2 u^2}\\Big] - \\tfrac12 (x - c_0) u,

    \\gamma(u) = \\prod_j (1 + \\lambda_j^2 u^2)^{1/4}
        \\exp\\Big(\\tfrac12 \\sum_j \\frac{\\delta_j^2 \\lambda_j^2 u^2}{1 + \\lambda_j^2 u^2}\\Big).

The integrand decays only like ``u^{-1-r/2}`` (``r`` positive eigenvalues) while it
oscillates with frequency ``omega = (x - c_0)/2``, so the integral is split at ``u = a``:
``[0, a]`` by adaptive Gauss-Kronrod (QAGS) and ``[a, inf)`` as two Fourier integrals
(QUADPACK's QAWF), writing ``beta(u) = phi(u) - omega u`` with ``phi`` slowly varying:
``sin beta = sin phi cos(omega u) - cos phi sin(omega u)``. The result is exact up to the
quadrature's absolute error, which is reported (no truncation of the range).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy import integrate

from ..errors import ModelError

#: Eigenvalues below this fraction of the largest are treated as zero (a constant term).
RANK_TOL = 1e-12


@dataclass(frozen=True)
class QuadraticFormTail:
    """``P(|theta|^2 > threshold)`` for a Gaussian ``theta``.

    Attributes
    ----------
    probability : float
        The tail probability, clipped to ``[0, 1]``.
    abserr : float
        Estimated absolute error (sum of the quadrature error estimates, divided by pi).
    threshold : float
        ``x`` in ``P(|theta|^2 > x)``.
    eigenvalues, noncentrality : ndarray (r,)
        The positive eigenvalues ``lambda_j`` of ``Sigma`` and the ``delta_j^2``.
    offset : float
        ``c_0``, the part of ``|theta|^2`` that is deterministic (null space of ``Sigma``).
    method : str
        ``"imhof"``, or ``"deterministic"`` when no randomness is left (or when
        ``x <= c_0``, where the answer is exactly 1).
    neval : int
        Integrand evaluations.
    success : bool
        Whether every quadrature call ended without a warning.
    message : str
    """

    probability: float
    abserr: float
    threshold: float
    eigenvalues: np.ndarray = field(repr=False)
    noncentrality: np.ndarray = field(repr=False)
    offset: float
    method: str
    neval: int
    success: bool = True
    message: str = ""


def _decompose(mean, cov):
    mu = np.atleast_1d(np.asarray(mean, dtype=float))
    if mu.ndim != 1:
        raise ModelError(f"mean: expected a vector, got shape {mu.shape}")
    p = mu.size
    Sigma = np.asarray(cov, dtype=float).reshape(p, p) if np.size(cov) == p * p else None
    if Sigma is None:
        raise ModelError(f"cov: expected shape ({p}, {p}), got {np.shape(cov)}")
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(Sigma))):
        raise ModelError("mean, cov: expected finite entries")
    if not np.allclose(Sigma, Sigma.T, rtol=1e-10, atol=1e-14 * max(1.0, float(np.max(np.abs(Sigma))))):
        raise ModelError("cov: expected a symmetric matrix")
    lam, V = np.linalg.eigh(0.5 * (Sigma + Sigma.T))
    scale = float(np.max(np.abs(lam), initial=0.0))
    if lam.size and lam.min() < -1e-10 * max(scale, 1e-300):
        raise ModelError(f"cov: expected positive semidefinite, smallest eigenvalue {lam.min():.3g}")
    b = V.T @ mu
    keep = lam > RANK_TOL * scale if scale > 0 else np.zeros(p, dtype=bool)
    return lam[keep], b[keep] ** 2 / lam[keep], float(np.sum(b[~keep] ** 2))


def gaussian_quadratic_tail(mean, cov, threshold, *, epsabs=1e-12, limit=500) -> QuadraticFormTail:
    """Exact ``P(|theta|^2 > threshold)`` for ``theta ~ N(mean, cov)`` (Imhof's formula).

    Parameters
    ----------
    mean : array_like (p,)
    cov : array_like (p, p)
        Symmetric positive semidefinite (singular allowed).
    threshold : float
        ``x``.
    epsabs : float
        Absolute tolerance of each quadrature call.
    limit : int
        Subintervals (QAGS) and cycles (QAWF) allowed.

    Returns
    -------
    QuadraticFormTail

    Notes
    -----
    The answer is ``1/2 +`` an integral, so its accuracy is absolute (about ``epsabs``),
    not relative: probabilities far below ``1e-10`` are not resolved.

    Examples
    --------
    >>> r = gaussian_quadratic_tail([0.0, 0.0], np.eye(2), 2.0)
    >>> abs(r.probability - np.exp(-1.0)) < 1e-10
    True
    """
    x = float(threshold)
    if not np.isfinite(x):
        raise ModelError(f"threshold: expected a finite number, got {threshold!r}")
    lam, d2, c0 = _decompose(mean, cov)
    xr = x - c0
    if lam.size == 0 or xr <= 0.0:
        # no randomness left, or |theta|^2 >= c0 >= x with a continuous positive part
        prob = 1.0 if (xr < 0.0 or (xr == 0.0 and lam.size)) else 0.0
        return QuadraticFormTail(probability=prob, abserr=0.0, threshold=x, eigenvalues=lam, noncentrality=d2,
                                 offset=c0, method="deterministic", neval=0)
    s = float(lam.max())
    lt, w = lam / s, 0.5 * xr / s          # u in units of 1/lambda_max; omega = (x - c0)/2

    # the integrands are called some 10^5 times per probability on a handful of eigenvalues:
    # plain floats and the math module (numpy's per-call overhead was 90% of a link report's time)
    terms = tuple(zip(map(float, lt), map(float, d2)))
    w = float(w)

    def phi_and_log_gamma(u):
        phi = log_q = quad = 0.0
        for lk, dk in terms:
            lu = lk * u
            lu2 = lu * lu
            q = 1.0 + lu2
            phi += math.atan(lu) + dk * lu / q
            log_q += math.log1p(lu2)
            quad += dk * lu2 / q
        return 0.5 * phi, 0.25 * log_q + 0.5 * quad

    def head(u):
        phi, lg = phi_and_log_gamma(u)
        return math.sin(phi - w * u) * math.exp(-lg) / u

    def tail_sin(u):     # multiplies cos(w u)
        phi, lg = phi_and_log_gamma(u)
        return math.sin(phi) * math.exp(-lg) / u

    def tail_cos(u):     # multiplies sin(w u)
        phi, lg = phi_and_log_gamma(u)
        return math.cos(phi) * math.exp(-lg) / u

    a = max(1.0, 2.0 * np.pi / w) if w < 2.0 * np.pi else 1.0
    messages = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", integrate.IntegrationWarning)
        i0, e0, info0 = integrate.quad(head, 0.0, a, epsabs=epsabs, epsrel=0.0, limit=limit, full_output=1)[:3]
        i1, e1, info1 = integrate.quad(tail_sin, a, np.inf, weight="cos", wvar=w, epsabs=epsabs, limlst=limit,
                                       full_output=1)[:3]
        i2, e2, info2 = integrate.quad(tail_cos, a, np.inf, weight="sin", wvar=w, epsabs=epsabs, limlst=limit,
                                       full_output=1)[:3]
    messages = [str(c.message) for c in caught if issubclass(c.category, integrate.IntegrationWarning)]
    neval = int(info0["neval"]) + int(info1["neval"]) + int(info2["neval"])
    prob = 0.5 + (i0 + i1 - i2) / np.pi
    err = (e0 + e1 + e2) / np.pi
    return QuadraticFormTail(
        probability=float(min(1.0, max(0.0, prob))), abserr=float(err), threshold=x, eigenvalues=lam,
        noncentrality=d2, offset=c0, method="imhof", neval=neval, success=not messages,
        message="; ".join(messages) if messages else "converged",
    )


__all__ = ["QuadraticFormTail", "gaussian_quadratic_tail", "RANK_TOL"]
