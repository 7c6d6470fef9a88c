"""The exact propagation-of-chaos distance of the Euler scheme with synchronous coupling.

With ``coupling=True`` the engine runs every agent ``x^k`` beside its mean field twin ``y^k``:
the same initial state and noise, the limit mean ``m`` in place of ``xbar^{-k}``. The
difference ``e = x^k - y^k`` has no noise of its own (the noises cancel) and obeys, step by
step with the gains at ``t_i``,

.. math::

    e_{i+1} = e_i + dt\\,[\\bar A_i e_i + \\bar\\Gamma_i (\\bar x^{-k}_i - m_i)], \\qquad e_0 = 0,

with ``Abar = A - B K``, ``Gbar = Gamma - B L``. So ``e`` is driven by the others' mean minus
the limit mean. For agent 0 (all agents are exchangeable without a deviator) the vector
``z = (x^0, xbar^{-0}, m, e)`` follows one linear Gaussian recursion
``z_{i+1} = Phi_i z_i + c_i dt + noise``: the first two blocks are the exact theory's
``xi = (x^0, xbar^{-0})`` (docs/finite_n.md), ``m_{i+1} = m_i + ((Abar + Gbar) m_i - B k) dt
+ D_0 dW^0`` shares the common noise with both, and ``e`` has none. Its exact mean and
covariance give

.. math::  E|x^k_T - y^k_T|^2 = \\operatorname{tr} \\operatorname{Cov}(e_K) + |E e_K|^2,

the expectation of the engine's ``chaos_T`` (``E e = 0``: every agent's mean is the limit
mean's). Cost: ``O(steps (4n)^3)``, independent of ``N``.
"""

from __future__ import annotations

import numpy as np

from ..model.timevar import frozen, is_time_varying
from ..policy import resolve_policy
from ._coupled import Coupled
from .moments import check_steps


def exact_chaos(model, policy, *, n_agents, steps) -> np.ndarray:
    """``E|x^k_t - y^k_t|^2`` on the Euler grid ``t_i = i T/steps`` (shape ``(steps + 1,)``).

    Parameters
    ----------
    model : LQModel
    policy : AffinePolicy or str
        The policy every agent plays (no deviator).
    n_agents : int or inf
        ``N``; at ``N = inf`` the distance is 0.
    steps : int
        Euler steps of the run.
    """
    pop = resolve_policy(model, policy)
    steps = check_steps(steps)
    cp = Coupled.build(model, n_agents)
    n = model.n
    dt = model.T / steps
    K, L, k = pop.sample(np.arange(steps) * dt)
    tv = is_time_varying(model)

    def noise_rate(m, c):
        """Noise covariance rate of z = (x0, m_o, m, e): Sigma_w for (x0, m_o), the common noise for m."""
        C0 = m.D0 @ m.D0.T
        Sig = np.zeros((4 * n, 4 * n))
        Sig[:2 * n, :2 * n] = c.Sigma_w
        for a in range(3):
            Sig[2 * n:3 * n, a * n:(a + 1) * n] = C0
            Sig[a * n:(a + 1) * n, 2 * n:3 * n] = C0
        return Sig

    Sig = None if tv else noise_rate(model, cp)
    mu = np.concatenate([cp.mu0, model.x0, np.zeros(n)])
    P = np.zeros((4 * n, 4 * n))
    P[:2 * n, :2 * n] = cp.P0
    out = np.empty(steps + 1)
    out[0] = 0.0
    for i in range(steps):
        m_i = frozen(model, i * dt)   # a time-varying model at the left point, like the gains
        if tv:
            Sig = noise_rate(m_i, cp.at(m_i))
        calA, b, _ = cp.drift(m_i, K[i], L[i], k[i], K[i], L[i], k[i])
        Abar = m_i.A - m_i.B @ K[i]
        Gbar = m_i.Gamma - m_i.B @ L[i]
        F = np.zeros((4 * n, 4 * n))
        F[:2 * n, :2 * n] = calA
        F[2 * n:3 * n, 2 * n:3 * n] = Abar + Gbar
        F[3 * n:, n:2 * n] = Gbar
        F[3 * n:, 2 * n:3 * n] = -Gbar
        F[3 * n:, 3 * n:] = Abar
        c = np.concatenate([b, -m_i.B @ k[i], np.zeros(n)])
        Phi = np.eye(4 * n) + dt * F
        mu = Phi @ mu + dt * c
        P = Phi @ P @ Phi.T + dt * Sig
        e_mu, e_cov = mu[3 * n:], P[3 * n:, 3 * n:]
        out[i + 1] = float(np.trace(e_cov) + e_mu @ e_mu)
    return out


__all__ = ["exact_chaos"]
