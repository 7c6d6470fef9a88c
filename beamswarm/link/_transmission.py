"""Bit-error rate and ergodic capacity under pointing loss: exact values for Gaussian ``theta``.

Conventions
-----------
``snr``
    the electrical signal-to-noise ratio at perfect alignment (``h = 1``), linear:
    ``snr = 10^(snr_dB / 10)`` (:func:`snr_from_db`).
``Q``
    the Gaussian tail function ``Q(x) = P(Z > x) = erfc(x / sqrt 2) / 2``.
Bit-error rate of on-off keying (intensity modulation, direct detection)
    the photocurrent is proportional to the received optical power, so the signal amplitude
    scales with the power factor ``h`` and the conditional bit-error rate is
    ``BER(h) = Q(h sqrt(snr))`` (:func:`ook_bit_error_rate`).
Ergodic capacity
    the electrical SNR scales with ``h^2``: ``C(h) = log2(1 + snr h^2)`` bits per channel use
    (:func:`shannon_capacity`).

Exact expectations
------------------
For any ``g`` continuously differentiable on ``[0, 1]`` and ``h in (0, 1]``,
``g(h) = g(1) - int_h^1 g'(s) ds = g(1) - int_0^1 g'(s) 1{h < s} ds``, so by Fubini

.. math::

    E\\,g(h) = g(1) - \\int_0^1 g'(s)\\, P(h < s)\\, ds,

one integral over the outage probability ``P(h < s) = P(|theta|^2 > -div^2 ln(s)/2)``
(:func:`~beamswarm.link.quadratic_tail`: two normal tails for ``p = 1``, the CDF of the
generalized chi-square by Imhof's formula for ``p > 1``). For the two metrics

.. math::

    E\\,Q(h\\sqrt{snr}) = Q(\\sqrt{snr}) + \\sqrt{snr}\\int_0^1 \\varphi(s\\sqrt{snr})\\,P(h<s)\\,ds,
    \\qquad
    E\\log_2(1 + snr\\,h^2) = \\log_2(1 + snr) - \\int_0^1 \\frac{2\\,snr\\,s}{(1 + snr\\,s^2)\\ln 2}
        P(h<s)\\,ds.

The outer integral is :func:`scipy.integrate.quad`; its error estimate plus the tail's own
error bound times ``int_0^1 |g'| = |g(1) - g(0)|`` (``g`` is monotone) is the reported
``abserr``. When ``theta`` is deterministic the value is ``g(h)`` exactly; when its
covariance is singular (``p > 1``) the kink of ``P(h < s)`` at ``exp(-2 c_0/div^2)`` is
given to ``quad`` as a break point.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import integrate, special

from ..errors import ModelError
from ..model import power_rate
from ._metrics import _check_divergence, _gaussian, quadratic_tail


def snr_from_db(snr_db) -> float:
    """Linear electrical SNR ``10^(snr_db/10)``: positive and finite, so ``|snr_db|`` below about 3000 dB."""
    v = float(snr_db)
    if not math.isfinite(v):
        raise ModelError(f"snr_db: expected a finite number of decibels, got {snr_db!r}")
    if abs(v) > MAX_SNR_DB:
        raise ModelError(f"snr_db = {v:g}: outside double precision's range (10^(dB/10) must be a positive "
                         f"finite number); expected -{MAX_SNR_DB:g} <= dB <= {MAX_SNR_DB:g}", field="snr_db")
    return 10.0 ** (v / 10.0)


#: Largest ``|snr_db|``: ``10^(300)`` and ``10^(-300)`` are normal doubles (the range ends near 10^308).
MAX_SNR_DB = 3000.0


def _check_snr(snr) -> float:
    v = float(snr)
    if not (math.isfinite(v) and v > 0.0):
        raise ModelError(f"snr: expected a positive finite linear SNR, got {snr!r}")
    return v


def ook_bit_error_rate(h, snr):
    """Conditional bit-error rate of on-off keying ``Q(h sqrt(snr))`` at power factors ``h``."""
    return special.ndtr(-np.asarray(h, dtype=float) * math.sqrt(_check_snr(snr)))


def shannon_capacity(h, snr):
    """Capacity ``log2(1 + snr h^2)`` (bits per channel use) at power factors ``h``."""
    h = np.asarray(h, dtype=float)
    return np.log1p(_check_snr(snr) * h * h) / math.log(2.0)


@dataclass(frozen=True)
class PowerExpectation:
    """An exact ``E g(h)`` for Gaussian ``theta``.

    Attributes
    ----------
    value : float
    abserr : float
        ``quad_abserr + tail_abserr``.
    quad_abserr : float
        :func:`scipy.integrate.quad`'s error estimate of the outer integral.
    tail_abserr : float
        ``max_s abserr(P(h < s)) * |g(1) - g(0)|``, the bound of what the tail's own error
        can contribute.
    method : str
        ``"normal"`` (``p = 1``), ``"imhof"`` (``p > 1``) or ``"deterministic"``.
    neval : int
        Evaluations of ``P(h < s)``.
    success : bool
    message : str
    """

    value: float
    abserr: float
    quad_abserr: float
    tail_abserr: float
    method: str
    neval: int
    success: bool = True
    message: str = "converged"


class _OutageCurve:
    """``s -> P(h < s)`` for one Gaussian ``theta``, cached (BER and capacity share nodes)."""

    def __init__(self, mean, cov, divergence, epsabs):
        self.m, self.S = _gaussian(mean, cov)
        if self.m.ndim != 1:
            raise ModelError(f"mean: expected a vector, got shape {self.m.shape}")
        self.a = power_rate(_check_divergence(divergence))
        self.epsabs = epsabs
        self.cache = {}
        self.max_err = 0.0
        self.failures = []
        probe = quadratic_tail(self.m, self.S, 1.0, epsabs=epsabs)
        self.deterministic = probe.eigenvalues.size == 0
        self.offset = float(probe.offset)
        self.method = "deterministic" if self.deterministic else probe.method

    def __call__(self, s: float) -> float:
        hit = self.cache.get(s)
        if hit is not None:
            return hit
        tail = quadratic_tail(self.m, self.S, -math.log(s) / self.a, epsabs=self.epsabs)
        self.max_err = max(self.max_err, tail.abserr)
        if not tail.success:
            self.failures.append(tail.message)
        self.cache[s] = tail.probability
        return tail.probability


def _expectation(curve: _OutageCurve, g, dg) -> PowerExpectation:
    """``E g(h) = g(1) - int_0^1 g'(s) P(h < s) ds`` (module docstring)."""
    if curve.deterministic:
        return PowerExpectation(value=float(g(math.exp(-curve.a * curve.offset))), abserr=0.0, quad_abserr=0.0,
                                tail_abserr=0.0, method="deterministic", neval=0)
    s0 = math.exp(-curve.a * curve.offset)
    points = [s0] if 0.0 < s0 < 1.0 and curve.offset > 0.0 else None
    before = len(curve.cache)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", integrate.IntegrationWarning)
        val, err = integrate.quad(lambda s: dg(s) * curve(s), 0.0, 1.0, epsabs=1e-12, epsrel=1e-10, limit=200,
                                  points=points)[:2]
    messages = [str(c.message) for c in caught if issubclass(c.category, integrate.IntegrationWarning)]
    messages += curve.failures
    tail_err = curve.max_err * abs(g(1.0) - g(0.0))
    return PowerExpectation(value=float(g(1.0) - val), abserr=float(err + tail_err), quad_abserr=float(err),
                            tail_abserr=float(tail_err), method=curve.method,
                            neval=len(curve.cache) - before, success=not messages,
                            message="; ".join(messages) if messages else "converged")


def _ber_functions(snr):
    r = math.sqrt(_check_snr(snr))
    return (lambda s: float(special.ndtr(-r * s))), (lambda s: -r * math.exp(-0.5 * r * r * s * s) / math.sqrt(2 * math.pi))


def _capacity_functions(snr):
    v = _check_snr(snr)
    ln2 = math.log(2.0)
    return (lambda s: math.log1p(v * s * s) / ln2), (lambda s: 2.0 * v * s / ((1.0 + v * s * s) * ln2))


def bit_error_rate(mean, cov, *, divergence, snr, epsabs=1e-12) -> PowerExpectation:
    """Exact ``E Q(h sqrt(snr))``, ``h = exp(-2|theta|^2/div^2)``, ``theta ~ N(mean, cov)``.

    .. math::  E\\,Q(h\\sqrt{snr}) = Q(\\sqrt{snr}) + \\sqrt{snr}\\int_0^1 \\varphi(s\\sqrt{snr})\\,P(h<s)\\,ds

    Parameters
    ----------
    mean : array_like (p,)
    cov : array_like (p, p)
    divergence : float
    snr : float
        Linear electrical SNR at perfect alignment (:func:`snr_from_db`).
    epsabs : float
        Absolute tolerance of each Imhof tail (``p > 1``).
    """
    return _expectation(_OutageCurve(mean, cov, divergence, epsabs), *_ber_functions(snr))


def ergodic_capacity(mean, cov, *, divergence, snr, epsabs=1e-12) -> PowerExpectation:
    """Exact ``E log2(1 + snr h^2)`` for ``theta ~ N(mean, cov)`` (bits per channel use).

    .. math::  E\\log_2(1+snr\\,h^2) = \\log_2(1+snr) - \\int_0^1 \\frac{2\\,snr\\,s}{(1+snr\\,s^2)\\ln 2}P(h<s)\\,ds
    """
    return _expectation(_OutageCurve(mean, cov, divergence, epsabs), *_capacity_functions(snr))


def transmission_metrics(mean, cov, *, divergence, snr, epsabs=1e-12) -> tuple[PowerExpectation, PowerExpectation]:
    """``(bit_error_rate, ergodic_capacity)`` of one Gaussian ``theta``, sharing the evaluations of ``P(h < s)``."""
    curve = _OutageCurve(mean, cov, divergence, epsabs)
    return _expectation(curve, *_ber_functions(snr)), _expectation(curve, *_capacity_functions(snr))


__all__ = ["snr_from_db", "ook_bit_error_rate", "shannon_capacity", "PowerExpectation", "bit_error_rate",
           "ergodic_capacity", "transmission_metrics"]
