"""Exact mean field limit cost of any affine policy, from its moment equations.

In the limit N -> infinity the others' mean is the conditional mean ``m_t`` of the
population given the common noise. Under ``u = -K x - L m - k``, split ``x = m + y``:

.. math::

    d\\mu = [(A - BK + \\Gamma - BL)\\mu - Bk] dt, \\qquad
    \\dot P_y = (A-BK)P_y + P_y(A-BK)' + DD', \\quad P_y(0) = \\Sigma_0,

    \\dot P_m = F P_m + P_m F' + D_0D_0', \\quad P_m(0) = 0, \\quad F = A - BK + \\Gamma - BL,

with ``mu = E m``, ``P_y = Cov(y)`` and ``P_m = Cov(m)`` (``y`` and ``m`` are independent).
The expected cost is a quadratic form in ``mu`` plus traces against ``P_y`` and ``P_m``.
This is a second, independent route to the solvers' closed-form payoffs, and the judge
of the social optimum (no Monte Carlo).
"""

from __future__ import annotations

import numpy as np

from .._ivp import integrate
from ..errors import SolverError
from ..model.timevar import breakpoints, frozen, is_time_varying

RTOL = 1e-11


def limit_cost(model, policy) -> float:
    """Per-agent expected cost ``J`` of ``policy`` in the mean field limit (a time-varying model's
    coefficients at the integrator's times, its terminal weights at ``T``)."""
    n = model.n
    I = np.eye(n)

    def blocks(m):
        return (m.A, m.B, m.Gamma, m.R, m.D @ m.D.T, m.D0 @ m.D0.T, (I - m.S).T @ m.Qbar @ (I - m.S), m.Q, m.Qbar)

    tv = is_time_varying(model)
    fixed = None if tv else blocks(model)
    mT = frozen(model, model.T)
    QbT_dev = (I - mT.S_T).T @ mT.Qbar_T @ (I - mT.S_T)

    def rhs(t, y):
        A, B, Gam, R, DD, DD0, Qb_dev, Q, Qbar = fixed if fixed is not None else blocks(frozen(model, t))
        K, L, k = (g[0] for g in policy.gains(np.array([t])))
        mu = y[:n]
        Py = y[n:n + n * n].reshape(n, n)
        Pm = y[n + n * n:n + 2 * n * n].reshape(n, n)
        Ay = A - B @ K
        F = Ay + Gam - B @ L
        KL = K + L
        v = KL @ mu + k
        cost = (mu @ (Q + Qb_dev) @ mu + v @ R @ v
                + np.sum((Q + K.T @ R @ K + Qbar) * Py)
                + np.sum((Q + KL.T @ R @ KL + Qb_dev) * Pm))
        return np.concatenate([F @ mu - B @ k, (Ay @ Py + Py @ Ay.T + DD).ravel(),
                               (F @ Pm + Pm @ F.T + DD0).ravel(), [0.5 * cost]])

    y0 = np.concatenate([model.x0, model.Sigma0.ravel(), np.zeros(n * n), [0.0]])
    scale = max(1.0, float(np.max(np.abs(model.x0))))
    sol = integrate(rhs, (0.0, model.T), y0, what=f"moment equations of policy '{policy.name}'", method="DOP853",
                    rtol=RTOL, atol=RTOL * scale, breakpoints=breakpoints(model))
    if not sol.success or not np.all(np.isfinite(sol.y[:, -1])):
        raise SolverError(f"moment equations of policy '{policy.name}' failed: {sol.message}")
    yT = sol.y[:, -1]
    mu = yT[:n]
    Py = yT[n:n + n * n].reshape(n, n)
    Pm = yT[n + n * n:n + 2 * n * n].reshape(n, n)
    terminal = (mu @ (mT.Q_T + QbT_dev) @ mu + np.sum((mT.Q_T + mT.Qbar_T) * Py)
                + np.sum((mT.Q_T + QbT_dev) * Pm))
    return float(yT[-1] + 0.5 * terminal)
