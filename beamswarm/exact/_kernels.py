"""Numba kernels of the exact moment equations (arrays and scalars in, preallocated out).

Notation (see :mod:`beamswarm.exact._coupled`): ``xi = (x^0, xbar^{-0})`` has mean ``mu``
and covariance ``P``; a deviation ``y^i`` of the others has covariance ``Y``; ``eta`` is the
mean field limit of the mean. ``(K, L, k)`` are the population gains, ``(K0, L0, k0)``
agent 0's, all at one time.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def coupled_drift(A, B, Gamma, K, L, k, K0, L0, k0, eps, calA, b, A_y, Fm):
    """Fill ``calA`` (2n,2n), ``b`` (2n,), ``A_y`` (n,n) and ``Fm = A + Gamma - B(K+L)``."""
    n = A.shape[0]
    Abar = A - B @ K
    Gbar = Gamma - B @ L
    calA[:n, :n] = A - B @ K0
    calA[:n, n:] = Gamma - B @ L0
    calA[n:, :n] = eps * Gbar
    calA[n:, n:] = Abar + (1.0 - eps) * Gbar
    b[:n] = -(B @ k0)
    b[n:] = -(B @ k)
    A_y[:, :] = Abar - eps * Gbar
    Fm[:, :] = Abar + Gbar


@njit(cache=True)
def _quad_cost(W, R, F, k, Z2, mz):
    """``1/2 E[z'(W + F'RF)z + 2 k'RF z + k'Rk]`` from ``E zz' = Z2`` and ``E z = mz``."""
    RF = R @ F
    Wt = W + F.T @ RF
    s = 0.0
    for i in range(Wt.shape[0]):
        for j in range(Wt.shape[1]):
            s += Wt[i, j] * Z2[i, j]
    lin = k @ RF
    return 0.5 * (s + 2.0 * (lin @ mz) + k @ (R @ k))


@njit(cache=True)
def cost_rates(R, W, M_xi, M_y, mu, P, Y, K, L, k, K0, L0, k0):
    """Running cost rates ``(1/2 E c^0, 1/2 E c^i)`` at one time."""
    n = Y.shape[0]
    m = K.shape[0]
    M2 = P + np.outer(mu, mu)
    F0 = np.empty((m, 2 * n))
    F0[:, :n] = K0
    F0[:, n:] = L0
    F = np.empty((m, 2 * n))
    F[:, :n] = K
    F[:, n:] = L
    c0 = _quad_cost(W, R, F0, k0, M2, mu)
    Z2 = M_xi @ M2 @ M_xi.T + M_y @ Y @ M_y.T
    c1 = _quad_cost(W, R, F, k, Z2, M_xi @ mu)
    return c0, c1


@njit(cache=True)
def terminal_costs(W_T, M_xi, M_y, mu, P, Y):
    """Terminal costs ``(1/2 E z'W_T z)`` of agent 0 and of another agent."""
    M2 = P + np.outer(mu, mu)
    Z2 = M_xi @ M2 @ M_xi.T + M_y @ Y @ M_y.T
    t0 = 0.0
    t1 = 0.0
    for i in range(W_T.shape[0]):
        for j in range(W_T.shape[1]):
            t0 += W_T[i, j] * M2[i, j]
            t1 += W_T[i, j] * Z2[i, j]
    return 0.5 * t0, 0.5 * t1


@njit(cache=True)
def moment_rhs(A, B, Gamma, R, W, M_xi, M_y, Sigma_w, sigma_y, eps,
               mu, P, Y, eta, K, L, k, K0, L0, k0, out):
    """Right side of the continuous moment equations, written into ``out``.

    ``out = [mu', vec P', vec Y', eta', 1/2 E c^0, 1/2 E c^i]`` with
    ``mu' = calA mu + b``, ``P' = calA P + P calA' + Sigma_w``,
    ``Y' = A_y Y + Y A_y' + sigma_y``, ``eta' = Fm eta - B k``.
    """
    n = A.shape[0]
    n2 = 2 * n
    calA = np.empty((n2, n2))
    b = np.empty(n2)
    A_y = np.empty((n, n))
    Fm = np.empty((n, n))
    coupled_drift(A, B, Gamma, K, L, k, K0, L0, k0, eps, calA, b, A_y, Fm)
    AP = calA @ P
    AY = A_y @ Y
    dmu = calA @ mu + b
    deta = Fm @ eta - B @ k
    pos = 0
    for i in range(n2):
        out[pos] = dmu[i]
        pos += 1
    for i in range(n2):
        for j in range(n2):
            out[pos] = AP[i, j] + AP[j, i] + Sigma_w[i, j]
            pos += 1
    for i in range(n):
        for j in range(n):
            out[pos] = AY[i, j] + AY[j, i] + sigma_y[i, j]
            pos += 1
    for i in range(n):
        out[pos] = deta[i]
        pos += 1
    c0, c1 = cost_rates(R, W, M_xi, M_y, mu, P, Y, K, L, k, K0, L0, k0)
    out[pos] = c0
    out[pos + 1] = c1


@njit(cache=True)
def euler_moments(A, B, Gamma, R, W, M_xi, M_y, Sigma_w, sigma_y, eps, dt,
                  Kp, Lp, kp, Kd, Ld, kd, mu, P, Y, eta, J):
    """Exact moments of the Euler-Maruyama recursion and its left-point running cost.

    ``mu[0], P[0], Y[0], eta[0]`` hold the initial values; steps ``i = 0..K-1`` fill the
    rest with ``mu_{i+1} = Phi_i mu_i + b_i dt``, ``P_{i+1} = Phi_i P_i Phi_i' + Sigma_w dt``,
    ``Phi_i = I + calA(t_i) dt`` (and likewise ``Y``, ``eta``), and accumulate
    ``J += dt * (1/2 E c^0(t_i), 1/2 E c^i(t_i))``.

    The model blocks ``A, B, Gamma, R, W, Sigma_w, sigma_y`` are stacks over the steps (one
    layer each when the coefficients are constant): step ``i`` reads layer ``i`` (or 0).
    """
    n = A.shape[1]
    n2 = 2 * n
    steps = Kp.shape[0]
    calA = np.empty((n2, n2))
    b = np.empty(n2)
    A_y = np.empty((n, n))
    Fm = np.empty((n, n))
    I2 = np.eye(n2)
    I1 = np.eye(n)
    J[0] = 0.0
    J[1] = 0.0
    varying = A.shape[0] > 1
    for i in range(steps):
        j = i if varying else 0
        c0, c1 = cost_rates(R[j], W[j], M_xi, M_y, mu[i], P[i], Y[i], Kp[i], Lp[i], kp[i], Kd[i], Ld[i], kd[i])
        J[0] += c0 * dt
        J[1] += c1 * dt
        coupled_drift(A[j], B[j], Gamma[j], Kp[i], Lp[i], kp[i], Kd[i], Ld[i], kd[i], eps, calA, b, A_y, Fm)
        Phi = I2 + dt * calA
        Phy = I1 + dt * A_y
        mu[i + 1] = Phi @ mu[i] + dt * b
        P[i + 1] = Phi @ P[i] @ Phi.T + dt * Sigma_w[j]
        Y[i + 1] = Phy @ Y[i] @ Phy.T + dt * sigma_y[j]
        eta[i + 1] = eta[i] + dt * (Fm @ eta[i] - B[j] @ kp[i])
