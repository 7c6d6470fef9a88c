"""A variance-reduced Monte Carlo estimator of the finite-N cost gap ``J^N - J^inf``.

Synchronous coupling runs every agent ``x^k`` beside its mean field twin ``y^k`` (same
noise and initial state, the limit mean ``m`` in place of ``xbar^{-k}``). Per replicate the
pathwise difference of the per-agent average costs

.. math::  \\Delta = \\frac1N\\sum_k [c(x^k, \\bar x^{-k}) - c(y^k, m)]

has mean exactly ``J^N_dt - J^inf_dt`` (the twins are the Euler-discretized limit), but its
standard deviation is ``O(N^{-1/2})`` while the gap is ``O(1/N)``. Because the stage cost
``c(z)`` is quadratic in ``z = (x, xbar)``, with ``z^k = (x^k, xbar^{-k})``, ``w^k = (y^k, m)``,

.. math::  c(z^k) - c(w^k) = \\nabla c(m, m)'\\delta^k + (w^k - (m,m))' H \\delta^k + \\tfrac12 \\delta^{k\\prime} H\\delta^k,
           \\qquad \\delta^k = z^k - w^k .

The average of the first term over agents is ``ell = grad c(m,m)' (ebar, zeta)`` where
``zeta = xbar - m`` is the fluctuation of the empirical mean and ``ebar = (1/N) sum_k (x^k -
y^k)``. Both are known in closed form per replicate: the empirical mean obeys the mean
recursion driven by the *average* own noise, so ``zeta_{i+1} = zeta_i + F_i zeta_i dt +
D dWbar_i`` is a zero-mean Gaussian process independent of the common noise, and
``ebar_{i+1} = ebar_i + [(A - BK_i) ebar_i + (Gamma - BL_i) zeta_i] dt`` is linear in it.
The coefficient ``grad c(m, m)`` depends on the common noise only. Hence ``E[ell] = 0``
exactly, and the estimator

.. math::  \\hat g = \\frac1R \\sum_r (\\Delta_r - \\ell_r)

is unbiased for the gap, with a remainder whose terms are products of two ``O(N^{-1/2})``
fluctuations: its standard deviation falls like ``1/N``, like the gap itself. The running
terms use the same left-point rule as the engine; the terminal cost adds its own term.
"""

from __future__ import annotations

import numpy as np

from ..errors import SimulationError
from ..model.timevar import on_grid


def _coefficients(model, times):
    """``coefficient(name, i)``: the model's field at ``times[i]`` (a time-varying model's on the grid,
    left-point like the engine; the terminal weights at ``T``)."""
    grid = on_grid(model, times)

    def coefficient(name, i=None):
        v = getattr(grid, name)
        return v[i] if (i is not None and np.ndim(v) == 3) else v

    return coefficient


def limit_mean_path(model, policy, steps):
    """The Euler recursion of the limit mean without common noise, ``m_0 .. m_K`` (K+1, n)."""
    dt = model.T / steps
    times = np.arange(steps + 1) * dt
    K, L, k = policy.sample(times)
    co = _coefficients(model, times)
    m = np.empty((steps + 1, model.n))
    m[0] = model.x0
    for i in range(steps):
        B = co("B", i)
        F = co("A", i) + co("Gamma", i) - B @ (K[i] + L[i])
        m[i + 1] = m[i] + (F @ m[i] - B @ k[i]) * dt
    return m


def gap_control_variate(model, policy, *, steps, mean_paths, limit_paths=None):
    """The zero-mean control variate ``ell_r`` of every replicate.

    Parameters
    ----------
    model : LQModel
    policy : AffinePolicy
        The policy every agent played (no deviator).
    steps : int
        Euler steps K of the run.
    mean_paths : ndarray (R, K+1, n)
        Empirical mean over agents at every step (a run with ``save_every=1``).
    limit_paths : ndarray (R, K+1, n), optional
        The limit mean ``m`` per replicate; computed (deterministic) when the model has no
        common noise.
    """
    mean_paths = np.asarray(mean_paths, dtype=float)
    R, S, n = mean_paths.shape
    if S != steps + 1:
        raise SimulationError(f"mean_paths: expected the empirical mean at all {steps + 1} steps (save_every=1), got {S}")
    if limit_paths is None:
        if model.has_common_noise:
            raise SimulationError("limit_paths: with common noise the limit mean is random; pass it per replicate")
        limit_paths = np.broadcast_to(limit_mean_path(model, policy, steps), mean_paths.shape)
    m = np.asarray(limit_paths, dtype=float)
    dt = model.T / steps
    times = np.arange(steps + 1) * dt
    K, L, k = policy.sample(times)
    co = _coefficients(model, times)
    I = np.eye(n)
    zeta = mean_paths - m
    ebar = np.zeros((R, n))
    ell = np.zeros(R)
    for i in range(steps):
        A, B, Gam, R_, Q, Qb, S_ = (co(name, i) for name in ("A", "B", "Gamma", "R", "Q", "Qbar", "S"))
        mi = m[:, i]
        u = -mi @ (K[i] + L[i]).T - k[i]                     # twin control at x = xbar = m
        Ru = u @ R_.T
        dev = mi @ (I - S_).T                                 # m - S m
        g_x = mi @ Q.T - Ru @ K[i] + dev @ Qb.T
        g_xb = -Ru @ L[i] - dev @ (Qb @ S_)                   # -L'Ru - S'Qbar(m - Sm)
        ell += dt * (np.einsum("ri,ri->r", g_x, ebar) + np.einsum("ri,ri->r", g_xb, zeta[:, i]))
        ebar = ebar + dt * (ebar @ (A - B @ K[i]).T + zeta[:, i] @ (Gam - B @ L[i]).T)
    mT = m[:, -1]
    Q_T, Qbar_T, S_T = co("Q_T"), co("Qbar_T"), co("S_T")
    devT = mT @ (I - S_T).T
    g_xT = mT @ Q_T.T + devT @ Qbar_T.T
    g_xbT = -devT @ (Qbar_T @ S_T)
    ell += np.einsum("ri,ri->r", g_xT, ebar) + np.einsum("ri,ri->r", g_xbT, zeta[:, -1])
    return ell
