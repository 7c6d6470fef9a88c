"""Optical link metrics of the tracking error and their exact values for Gaussian ``theta``.

A transceiver that misses its partner by the angle ``theta = C x`` (``p`` components)
receives the power factor

.. math::

    h = \\exp\\!\\big(-2\\,|\\theta|^2 / \\mathrm{div}^2\\big) \\in (0, 1],

with ``div`` the beam divergence. Every metric here is a function of ``q = |theta|^2`` with
``theta ~ N(m, S)``, i.e. of a generalized chi-square variable
``q = sum_j lambda_j (z_j + delta_j)^2 + c_0`` (``lambda_j`` the eigenvalues of ``S``):

``mean power factor``
    ``E h = det(I + 2aS)^{-1/2} exp(-a m'(I + 2aS)^{-1} m)``, ``a = 2/div^2``
    (:func:`mean_power_factor`);
``outage probability``
    ``P(h < tau) = P(q > c)``, ``c = -div^2 ln(tau) / 2`` (:func:`outage_threshold`,
    :func:`outage_probability`): for ``p = 1`` two normal tails, for ``p > 1`` Imhof's
    inversion of the characteristic function (:mod:`beamswarm.exact.quadratic_forms`).

Further metrics of the same kind (bit-error rate ``E Q(h sqrt(snr))``, ergodic capacity
``E log2(1 + snr h^2)``) are expectations ``E g(q)`` for a smooth ``g``, and follow from the
tail of ``q`` by ``E g(q) = g(c_0) + int_{c_0}^inf g'(x) P(q > x) dx``; a two-way link needs
the joint law of two agents' ``theta``, which :class:`~beamswarm.link.ThetaLaw` provides
through the moments of ``xi``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import integrate, special

from ..errors import ModelError
from ..exact import gaussian_attenuation
from ..exact.quadratic_forms import QuadraticFormTail, gaussian_quadratic_tail
from ..model import power_rate
from ..tables import LongTable
from ._law import ThetaLaw, theta_law

#: Relative rounding error granted to the closed-form (normal) outage of ``p = 1``.
NORMAL_RTOL = 8.0 * np.finfo(float).eps


def _check_divergence(divergence) -> float:
    div = float(divergence)
    if not (math.isfinite(div) and div > 0.0):
        raise ModelError(f"divergence: expected a positive finite angle, got {divergence!r}")
    return div


def _check_tau(tau) -> float:
    t = float(tau)
    if not 0.0 < t < 1.0:
        raise ModelError(f"tau: expected an outage threshold 0 < tau < 1 on the power factor, got {tau!r}")
    return t


def power_factor(theta, divergence):
    """Received-power factor ``h = exp(-2|theta|^2 / div^2)`` of pointing errors ``theta``.

    Parameters
    ----------
    theta : array_like (..., p)
        Tracking errors, components on the last axis.
    divergence : float
        Beam divergence ``div`` (same angle unit as ``theta``).

    Returns
    -------
    ndarray (...)
    """
    th = np.asarray(theta, dtype=float)
    return np.exp(-power_rate(_check_divergence(divergence)) * np.sum(th * th, axis=-1))


def _gaussian(mean, cov):
    m = np.asarray(mean, dtype=float)
    if m.ndim == 0:
        m = m.reshape(1)
    p = m.shape[-1]
    S = np.asarray(cov, dtype=float)
    if S.shape != m.shape + (p,):
        raise ModelError(f"cov: expected shape {m.shape + (p,)}, got {S.shape}")
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(S))):
        raise ModelError("mean, cov: expected finite entries")
    return m, S


def mean_power_factor(mean, cov, divergence):
    """Exact ``E exp(-2|theta|^2/div^2)`` for ``theta ~ N(mean, cov)``.

    .. math::

        E\\,h = \\det(I + 2aS)^{-1/2} \\exp\\big(-a\\, m'(I + 2aS)^{-1} m\\big),
        \\qquad a = 2/\\mathrm{div}^2,

    the Gaussian integral :func:`beamswarm.exact.exact_cost` uses for its ``attenuation``
    (this is a public front to that one implementation).

    Parameters
    ----------
    mean : array_like (..., p)
    cov : array_like (..., p, p)
        Positive semidefinite; leading axes are broadcast as a stack.
    divergence : float

    Returns
    -------
    float or ndarray (...)
    """
    m, S = _gaussian(mean, cov)
    a = power_rate(_check_divergence(divergence))
    p = m.shape[-1]
    out = gaussian_attenuation(a, m.reshape(-1, p), S.reshape(-1, p, p)).reshape(m.shape[:-1])
    return float(out) if out.ndim == 0 else out


def outage_threshold(divergence, tau) -> float:
    """``c`` with ``exp(-2c/div^2) = tau``, so that ``h < tau  <=>  |theta|^2 > c``.

    ``c = -div^2 ln(tau) / 2`` for ``0 < tau < 1``.
    """
    return -_check_divergence(divergence) ** 2 * math.log(_check_tau(tau)) / 2.0


def _normal_tail(m, s2, c) -> QuadraticFormTail:
    """``P(theta^2 > c)`` for scalar ``theta ~ N(m, s2)``, ``s2 > 0``, ``c > 0``."""
    s, r = math.sqrt(s2), math.sqrt(c)
    prob = float(special.ndtr(-((r - m) / s)) + special.ndtr((-r - m) / s))
    return QuadraticFormTail(probability=prob, abserr=NORMAL_RTOL * prob, threshold=float(c),
                             eigenvalues=np.array([s2]), noncentrality=np.array([m * m / s2]), offset=0.0,
                             method="normal", neval=0, message="closed form")


def quadratic_tail(mean, cov, threshold, *, epsabs=1e-12) -> QuadraticFormTail:
    """``P(|theta|^2 > threshold)`` for ``theta ~ N(mean, cov)``: the law behind the outage.

    ``p = 1`` with positive variance: the closed form
    ``Phi((m - r)/s) + Phi((-r - m)/s)``, ``r = sqrt(threshold)`` (equal to the noncentral
    chi-square tail ``ncx2.sf(threshold/s^2, 1, m^2/s^2)``), exact to rounding. Otherwise
    :func:`beamswarm.exact.quadratic_forms.gaussian_quadratic_tail` (Imhof's formula, exact up
    to its reported quadrature error ``abserr``; scipy has no generalized chi-square law).
    """
    m, S = _gaussian(mean, cov)
    if m.ndim != 1:
        raise ModelError(f"mean: expected a vector, got shape {m.shape}")
    c = float(threshold)
    if m.size == 1 and S[0, 0] > 0.0 and c > 0.0 and math.isfinite(c):
        return _normal_tail(float(m[0]), float(S[0, 0]), c)
    return gaussian_quadratic_tail(m, S, c, epsabs=epsabs)


def outage_probability(mean, cov, *, divergence, tau, epsabs=1e-12) -> QuadraticFormTail:
    """Exact outage probability ``P(h < tau) = P(|theta|^2 > c)`` for ``theta ~ N(mean, cov)``.

    Parameters
    ----------
    mean : array_like (p,)
    cov : array_like (p, p)
        Positive semidefinite (singular allowed).
    divergence : float
        Beam divergence.
    tau : float
        Threshold on the power factor, ``0 < tau < 1``; ``c = -div^2 ln(tau)/2``.
    epsabs : float
        Absolute tolerance of the Imhof quadrature (``p > 1``).

    Returns
    -------
    QuadraticFormTail
        ``probability``, ``abserr`` and ``method``: ``"normal"`` (``p = 1``, closed form),
        ``"imhof"`` (``p > 1``) or ``"deterministic"`` (no randomness left).
    """
    return quadratic_tail(mean, cov, outage_threshold(divergence, tau), epsabs=epsabs)


@dataclass(frozen=True)
class OutageProbability:
    """Exact outage probability at one time, per agent and for agent 0.

    Attributes
    ----------
    time, tau, threshold : float
        ``t``, the power threshold ``tau`` and ``c = -div^2 ln(tau)/2``.
    probability : float
        ``P(h_t < tau)`` of a uniformly drawn agent, ``(1/N) P_0 + (1 - 1/N) P_1``.
    probability_agent0 : float
        Agent 0's ``P_0``.
    abserr, abserr_agent0 : float
        Error bounds of the two (quadrature error, or rounding for the closed form).
    method : str
        ``"normal"``, ``"imhof"`` or ``"deterministic"`` (of the others' component).
    success : bool
    message : str
    """

    time: float
    tau: float
    threshold: float
    probability: float
    probability_agent0: float
    abserr: float
    abserr_agent0: float
    method: str
    success: bool = True
    message: str = ""


def exact_outage(law: ThetaLaw, *, divergence, tau, index=-1, epsabs=1e-12) -> OutageProbability:
    """Exact ``P(h < tau)`` at ``law.times[index]`` from the Gaussian laws of ``theta``.

    Without a deviator (both components equal to ``rtol = 1e-13``) one tail is computed and
    used for both.
    """
    c = outage_threshold(divergence, tau)
    (w0, m0, S0), (w1, m1, S1) = law.components(index)
    first = quadratic_tail(m0, S0, c, epsabs=epsabs)
    tails = [first, first if law.exchangeable(index) else quadratic_tail(m1, S1, c, epsabs=epsabs)]
    ok = all(t.success for t in tails)
    return OutageProbability(
        time=float(law.times[index]), tau=float(tau), threshold=c,
        probability=w0 * tails[0].probability + w1 * tails[1].probability,
        probability_agent0=tails[0].probability,
        abserr=w0 * tails[0].abserr + w1 * tails[1].abserr, abserr_agent0=tails[0].abserr,
        method=tails[1].method, success=ok,
        message="converged" if ok else "; ".join(t.message for t in tails if not t.success))


def time_average(times, values):
    """``(1/(t_end - t_0)) int values dt`` by the trapezoid rule on ``times`` (last axis)."""
    t = np.asarray(times, dtype=float)
    return integrate.trapezoid(values, t, axis=-1) / (t[-1] - t[0])


@dataclass(frozen=True)
class LinkMetrics:
    """Exact link metrics over time, per agent (uniformly drawn) and for agent 0.

    Attributes
    ----------
    times : ndarray (nt,)
    divergence, tau, threshold : float
        Beam divergence, outage threshold on the power factor and ``c = -div^2 ln(tau)/2``.
    theta_msq, theta_msq_agent0 : ndarray (nt,)
        ``E |theta_t|^2``.
    power, power_agent0 : ndarray (nt,)
        ``E h_t`` (the ``attenuation`` of :class:`~beamswarm.exact.ExactCost`).
    outage, outage_agent0 : ndarray (nt,)
        ``P(h_t < tau)``.
    outage_abserr : ndarray (nt,)
        Error bound of ``outage`` at each time.
    outage_method : str
        How the outage was computed: ``"normal"`` (``p = 1``), ``"imhof"`` (``p > 1``).
    n_agents : float
    success : bool
        Whether every outage quadrature converged.
    message : str
    """

    times: np.ndarray
    divergence: float
    tau: float
    threshold: float
    theta_msq: np.ndarray = field(repr=False)
    theta_msq_agent0: np.ndarray = field(repr=False)
    power: np.ndarray = field(repr=False)
    power_agent0: np.ndarray = field(repr=False)
    outage: np.ndarray = field(repr=False)
    outage_agent0: np.ndarray = field(repr=False)
    outage_abserr: np.ndarray = field(repr=False)
    outage_method: str
    n_agents: float
    success: bool = True
    message: str = ""

    @property
    def rms(self) -> np.ndarray:
        """RMS tracking error ``sqrt(E|theta_t|^2)``."""
        return np.sqrt(self.theta_msq)

    @property
    def rms_agent0(self) -> np.ndarray:
        return np.sqrt(self.theta_msq_agent0)

    def time_average(self, quantity: str) -> float:
        """``(1/T) int_0^T quantity dt`` (trapezoid on :attr:`times`); ``"rms"`` averages ``E|theta|^2``.

        So ``time_average("rms") = sqrt((1/T) int E|theta|^2 dt)``, the RMS over ``[0, T]``.
        """
        if quantity in ("rms", "rms_agent0"):
            msq = self.theta_msq if quantity == "rms" else self.theta_msq_agent0
            return math.sqrt(time_average(self.times, msq))
        if quantity not in _SERIES:
            raise ValueError(f"quantity: expected one of {', '.join(_SERIES + ('rms', 'rms_agent0'))}, "
                             f"got {quantity!r}")
        return float(time_average(self.times, getattr(self, quantity)))

    def to_pandas(self):
        """Long format (:data:`beamswarm.tables.LONG_COLUMNS`), one row per quantity and time."""
        tab = LongTable()
        for name in _SERIES:
            tab.series(name, self.times, getattr(self, name))
        return tab.frame(method=self.outage_method, n_agents=self.n_agents, tau=self.tau,
                         divergence=self.divergence)


_SERIES = ("theta_msq", "theta_msq_agent0", "power", "power_agent0", "outage", "outage_agent0")


def link_metrics(model, exact, *, tau, epsabs=1e-12) -> LinkMetrics:
    """Exact link metrics at every time of an :class:`~beamswarm.exact.ExactCost`.

    The mean square and mean power factor are the ones ``exact`` carries; the outage is
    :func:`exact_outage` at each time (for ``p > 1`` one Imhof quadrature per time, about
    10 ms each).

    Parameters
    ----------
    model : LQModel
        Gives ``C`` and the divergence.
    exact : ExactCost
    tau : float
        Outage threshold on the power factor, ``0 < tau < 1``.

    Returns
    -------
    LinkMetrics
    """
    law = theta_law(model, exact)
    outs = [exact_outage(law, divergence=model.divergence, tau=tau, index=i, epsabs=epsabs)
            for i in range(law.times.size)]
    arrays = {name: np.array([getattr(o, name) for o in outs]) for name in
              ("probability", "probability_agent0", "abserr")}
    for arr in arrays.values():
        arr.setflags(write=False)
    failed = [f"t={o.time:g}: {o.message}" for o in outs if not o.success]
    methods = {o.method for o in outs} - {"deterministic"}
    return LinkMetrics(
        times=exact.times, divergence=float(model.divergence), tau=float(tau),
        threshold=outage_threshold(model.divergence, tau), theta_msq=exact.theta_msq,
        theta_msq_agent0=exact.theta_msq_agent0, power=exact.attenuation, power_agent0=exact.attenuation_agent0,
        outage=arrays["probability"], outage_agent0=arrays["probability_agent0"], outage_abserr=arrays["abserr"],
        outage_method=methods.pop() if len(methods) == 1 else ("deterministic" if not methods else "mixed"),
        n_agents=exact.n_agents, success=not failed, message="; ".join(failed) if failed else "converged")


__all__ = ["power_factor", "mean_power_factor", "outage_threshold", "quadratic_tail", "outage_probability",
           "OutageProbability", "exact_outage", "time_average", "LinkMetrics", "link_metrics", "NORMAL_RTOL"]
