"""The exact Gaussian law of the tracking error ``theta = C x`` from exact finite-N moments.

:func:`beamswarm.exact.exact_cost` carries the N-agent system by ``xi = (x^0, xbar^{-0})``
(agent 0 and the mean of the others) and one deviation ``y^i = x^i - xbar^{-0}``, independent
of ``xi``, with mean 0 (docs/finite_n.md, section 1). Hence, at each time,

.. math::

    \\theta^0 = C x^0 \\sim N\\big(C\\mu_\\xi^{(0)},\\; C P_{00} C'\\big), \\qquad
    \\theta^i = C(\\bar x^{-0} + y^i) \\sim N\\big(C\\mu_\\xi^{(1)},\\; C (P_{11} + Y) C'\\big),

with ``mu_xi = (mu^(0), mu^(1))`` and ``P = [[P_00, P_01], [P_10, P_11]]`` the mean and
covariance of ``xi`` and ``Y`` that of ``y^i``. An agent drawn uniformly at random has the
mixture law ``(1/N) N(agent 0) + (1 - 1/N) N(others)``; without a deviator both components
are the same Gaussian (exchangeability).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ModelError


@dataclass(frozen=True)
class ThetaLaw:
    """Gaussian laws of agent 0's and of any other agent's ``theta = C x`` at each time.

    Attributes
    ----------
    times : ndarray (nt,)
        The times of the :class:`~beamswarm.exact.ExactCost` it came from.
    weight_agent0 : float
        ``1/N``, the share of agent 0 in the per-agent average (0 at ``N = inf``).
    mean_agent0, cov_agent0 : ndarray (nt, p), (nt, p, p)
        ``E theta^0_t`` and ``Cov theta^0_t``.
    mean_others, cov_others : ndarray (nt, p), (nt, p, p)
        The same for any agent ``i >= 1``.
    n_agents : float
        ``N`` (may be ``inf``).
    deviator : str or None
        Agent 0's policy when it deviates.
    """

    times: np.ndarray
    weight_agent0: float
    mean_agent0: np.ndarray = field(repr=False)
    cov_agent0: np.ndarray = field(repr=False)
    mean_others: np.ndarray = field(repr=False)
    cov_others: np.ndarray = field(repr=False)
    n_agents: float
    deviator: str | None = None

    @property
    def p(self) -> int:
        """Dimension of ``theta``."""
        return int(self.mean_agent0.shape[-1])

    def components(self, index=-1):
        """``((1/N, mean_0, cov_0), (1 - 1/N, mean_1, cov_1))`` at ``times[index]``."""
        w0 = self.weight_agent0
        return ((w0, self.mean_agent0[index], self.cov_agent0[index]),
                (1.0 - w0, self.mean_others[index], self.cov_others[index]))

    @property
    def mean(self) -> np.ndarray:
        """Per-agent average ``E theta_t``, ``(nt, p)``."""
        w0 = self.weight_agent0
        return w0 * self.mean_agent0 + (1.0 - w0) * self.mean_others

    @property
    def cov(self) -> np.ndarray:
        """Covariance of a uniformly drawn agent's ``theta_t`` (of the mixture), ``(nt, p, p)``.

        ``sum_c w_c (S_c + m_c m_c') - m m'``; the mixture is Gaussian only when its two
        components coincide (no deviator).
        """
        w0 = self.weight_agent0
        m = self.mean
        second = (w0 * (self.cov_agent0 + np.einsum("ti,tj->tij", self.mean_agent0, self.mean_agent0))
                  + (1.0 - w0) * (self.cov_others + np.einsum("ti,tj->tij", self.mean_others, self.mean_others)))
        return second - np.einsum("ti,tj->tij", m, m)

    @property
    def msq_agent0(self) -> np.ndarray:
        """``E |theta^0_t|^2 = |m_0|^2 + tr S_0``, ``(nt,)``."""
        return np.sum(self.mean_agent0 ** 2, axis=-1) + np.trace(self.cov_agent0, axis1=-2, axis2=-1)

    @property
    def msq(self) -> np.ndarray:
        """Per-agent average ``E |theta_t|^2``, ``(nt,)``."""
        w0 = self.weight_agent0
        msq1 = np.sum(self.mean_others ** 2, axis=-1) + np.trace(self.cov_others, axis1=-2, axis2=-1)
        return w0 * self.msq_agent0 + (1.0 - w0) * msq1

    def exchangeable(self, index=-1, *, rtol=1e-13) -> bool:
        """Whether agent 0's law equals the others' at ``times[index]`` (to ``rtol``)."""
        (_, m0, S0), (_, m1, S1) = self.components(index)
        return bool(np.allclose(m0, m1, rtol=rtol, atol=0) and np.allclose(S0, S1, rtol=rtol, atol=0))


def require_optics(model) -> None:
    """Link metrics need the tracking-error output ``C`` and the beam ``divergence``."""
    if not model.has_power_factor:
        missing = "C (the tracking-error output)" if not model.has_tracking_error else "divergence"
        raise ModelError(f"model '{model.name}' has no {missing}: link metrics need C and divergence")


def theta_law(model, exact) -> ThetaLaw:
    """The exact Gaussian laws of ``theta = C x`` from exact finite-N moments.

    Parameters
    ----------
    model : LQModel
        The model ``exact`` was computed for (its ``C`` and ``n``).
    exact : ExactCost
        From :func:`beamswarm.exact.exact_cost` (continuous or Euler).

    Returns
    -------
    ThetaLaw
        Agent 0: ``N(C mu_xi[:n], C P[:n, :n] C')``; any other agent:
        ``N(C mu_xi[n:], C (P[n:, n:] + Y) C')``.
    """
    require_optics(model)
    n, C = model.n, np.asarray(model.C, dtype=float)
    mu, P, Y = exact.xi_mean, exact.xi_cov, exact.deviation_cov
    if mu.shape[-1] != 2 * n or Y.shape[-1] != n:
        raise ModelError(f"exact: moments of a state of size {mu.shape[-1] // 2}, the model has n = {n}")
    # one time at a time, so each law is bitwise the matrix-vector product C @ mu_t
    m0 = np.array([C @ m[:n] for m in mu])
    m1 = np.array([C @ m[n:] for m in mu])
    S0 = np.array([C @ Pt[:n, :n] @ C.T for Pt in P])
    S1 = np.array([C @ (Pt[n:, n:] + Yt) @ C.T for Pt, Yt in zip(P, Y)])
    for arr in (m0, m1, S0, S1):
        arr.setflags(write=False)
    N = exact.n_agents
    return ThetaLaw(times=exact.times, weight_agent0=0.0 if math.isinf(N) else 1.0 / N,
                    mean_agent0=m0, cov_agent0=S0, mean_others=m1, cov_others=S1, n_agents=N,
                    deviator=exact.deviator)


__all__ = ["ThetaLaw", "theta_law"]
