"""The exact moment equations' arithmetic, in numpy (arrays and scalars in, preallocated out).

Notation (see :mod:`beamswarm.exact._coupled`): ``xi = (x^0, xbar^{-0})`` has mean ``mu``
and covariance ``P``; a deviation ``y^i`` of the others has covariance ``Y``; ``eta`` is the
mean field limit of the mean. ``(K, L, k)`` are the population gains, ``(K0, L0, k0)``
agent 0's, all at one time (or stacked over the steps, leading axis).

numpy, not numba: the matrices are ``2n x 2n`` (n the state size), the continuous right side
is called from scipy's integrator (a Python call per evaluation either way) and the Euler
recursion is four small products a step, the rest batched over the steps. Compiled, these
functions cost about 40 s of CPU on a cold numba cache and saved milliseconds a run.
"""

from __future__ import annotations

import numpy as np


def _T(a):
    return np.swapaxes(a, -1, -2)


def coupled_drift(A, B, Gamma, K, L, k, K0, L0, k0, eps):
    """``(calA (.., 2n, 2n), b (.., 2n), A_y (.., n, n), Fm (.., n, n))`` with
    ``Fm = A + Gamma - B (K + L)``; any leading (step) axes broadcast."""
    n = A.shape[-1]
    Abar = A - B @ K
    Gbar = Gamma - B @ L
    lead = np.broadcast_shapes(Abar.shape[:-2], (B @ K0).shape[:-2])
    calA = np.empty(lead + (2 * n, 2 * n))
    calA[..., :n, :n] = A - B @ K0
    calA[..., :n, n:] = Gamma - B @ L0
    calA[..., n:, :n] = eps * Gbar
    calA[..., n:, n:] = Abar + (1.0 - eps) * Gbar
    b = np.empty(lead + (2 * n,))
    b[..., :n] = -(B @ k0[..., None])[..., 0]
    b[..., n:] = -(B @ k[..., None])[..., 0]
    return calA, b, Abar - eps * Gbar, Abar + Gbar


def _quad_cost(W, R, F, k, Z2, mz):
    """``1/2 E[z'(W + F'RF)z + 2 k'RF z + k'Rk]`` from ``E zz' = Z2`` and ``E z = mz`` (batched)."""
    RF = R @ F
    Wt = W + _T(F) @ RF
    s = np.sum(Wt * Z2, axis=(-2, -1))
    lin = (k[..., None, :] @ RF)[..., 0, :]
    Rk = (R @ k[..., None])[..., 0]
    return 0.5 * (s + 2.0 * np.sum(lin * mz, axis=-1) + np.sum(k * Rk, axis=-1))


def cost_rates(R, W, M_xi, M_y, mu, P, Y, K, L, k, K0, L0, k0):
    """Running cost rates ``(1/2 E c^0, 1/2 E c^i)`` at one time (or at each step, batched)."""
    M2 = P + mu[..., :, None] * mu[..., None, :]
    F0 = np.concatenate([K0, L0], axis=-1)
    F = np.concatenate([K, L], axis=-1)
    c0 = _quad_cost(W, R, F0, k0, M2, mu)
    Z2 = M_xi @ M2 @ M_xi.T + M_y @ Y @ M_y.T
    c1 = _quad_cost(W, R, F, k, Z2, (M_xi @ mu[..., None])[..., 0])
    return c0, c1


def terminal_costs(W_T, M_xi, M_y, mu, P, Y):
    """Terminal costs ``(1/2 E z'W_T z)`` of agent 0 and of another agent."""
    M2 = P + np.outer(mu, mu)
    Z2 = M_xi @ M2 @ M_xi.T + M_y @ Y @ M_y.T
    return 0.5 * float(np.sum(W_T * M2)), 0.5 * float(np.sum(W_T * Z2))


def moment_rhs(A, B, Gamma, R, W, M_xi, M_y, Sigma_w, sigma_y, eps,
               mu, P, Y, eta, K, L, k, K0, L0, k0, out):
    """Right side of the continuous moment equations, written into ``out``.

    ``out = [mu', vec P', vec Y', eta', 1/2 E c^0, 1/2 E c^i]`` with
    ``mu' = calA mu + b``, ``P' = calA P + P calA' + Sigma_w``,
    ``Y' = A_y Y + Y A_y' + sigma_y``, ``eta' = Fm eta - B k``.
    """
    n = A.shape[0]
    n2 = 2 * n
    calA, b, A_y, Fm = coupled_drift(A, B, Gamma, K, L, k, K0, L0, k0, eps)
    AP = calA @ P
    AY = A_y @ Y
    o = 0
    out[o:o + n2] = calA @ mu + b
    o += n2
    out[o:o + n2 * n2] = (AP + AP.T + Sigma_w).ravel()
    o += n2 * n2
    out[o:o + n * n] = (AY + AY.T + sigma_y).ravel()
    o += n * n
    out[o:o + n] = Fm @ eta - B @ k
    out[o + n], out[o + n + 1] = cost_rates(R, W, M_xi, M_y, mu, P, Y, K, L, k, K0, L0, k0)


def euler_moments(A, B, Gamma, R, W, M_xi, M_y, Sigma_w, sigma_y, eps, dt,
                  Kp, Lp, kp, Kd, Ld, kd, mu, P, Y, eta, J):
    """Exact moments of the Euler-Maruyama recursion and its left-point running cost.

    ``mu[0], P[0], Y[0], eta[0]`` hold the initial values; steps ``i = 0..K-1`` fill the
    rest with ``mu_{i+1} = Phi_i mu_i + b_i dt``, ``P_{i+1} = Phi_i P_i Phi_i' + Sigma_w dt``,
    ``Phi_i = I + calA(t_i) dt`` (and likewise ``Y``, ``eta``), and accumulate
    ``J = dt * sum_i (1/2 E c^0(t_i), 1/2 E c^i(t_i))`` (in step order).

    The model blocks ``A, B, Gamma, R, W, Sigma_w, sigma_y`` are stacks over the steps (one
    layer each when the coefficients are constant): step ``i`` reads layer ``i`` (or 0).
    """
    n = A.shape[1]
    steps = Kp.shape[0]
    calA, b, A_y, Fm = coupled_drift(A, B, Gamma, Kp, Lp, kp, Kd, Ld, kd, eps)
    Phi = np.eye(2 * n) + dt * calA
    Phy = np.eye(n) + dt * A_y
    drift_eta = -(B @ kp[..., None])[..., 0]
    varying = A.shape[0] > 1
    for i in range(steps):
        j = i if varying else 0
        mu[i + 1] = Phi[i] @ mu[i] + dt * b[i]
        P[i + 1] = Phi[i] @ P[i] @ Phi[i].T + dt * Sigma_w[j]
        Y[i + 1] = Phy[i] @ Y[i] @ Phy[i].T + dt * sigma_y[j]
        eta[i + 1] = eta[i] + dt * (Fm[i] @ eta[i] + drift_eta[i])
    c0, c1 = cost_rates(R, W, M_xi, M_y, mu[:-1], P[:-1], Y[:-1], Kp, Lp, kp, Kd, Ld, kd)
    # sequential sums in step order (cumsum adds left to right)
    J[0] = np.cumsum(c0 * dt)[-1] if steps else 0.0
    J[1] = np.cumsum(c1 * dt)[-1] if steps else 0.0
