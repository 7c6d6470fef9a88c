"""Linear-quadratic regulators with affine drift and Gaussian noise, continuous and Euler.

Both solvers minimise

.. math::

    \\tfrac12 E\\Big[\\int_0^T z'Q_z z + u'Ru\\,dt + z_T'Q_{zT}z_T\\Big], \\qquad
    dz = (A(t) z + B u + b(t))dt + \\text{noise of covariance rate } \\Sigma_w,

over all adapted controls, from ``z_0 ~ N(mu0, P0)``. The value is
``V_t(z) = 1/2 z'Pi_t z + s_t'z + r_t`` and the optimal control ``u = -G_t z - g_t``.

Continuous time (Riccati equations, integrated backward with DOP853):

.. math::

    -\\dot\\Pi = A'\\Pi + \\Pi A - \\Pi B R^{-1}B'\\Pi + Q_z,\\quad
    -\\dot s = (A - BR^{-1}B'\\Pi)'s + \\Pi b,\\quad
    -\\dot r = \\tfrac12 tr(\\Pi\\Sigma_w) + s'b - \\tfrac12 s'BR^{-1}B's,

``G = R^{-1}B'Pi``, ``g = R^{-1}B's``.

The Euler solution also keeps ``H_i`` (the Hessian ``dt H_i`` of the step's Q-function in
``u``), so that a policy's regret is ``1/2 dt sum_i E (u_i - u*_i)'H_i(u_i - u*_i)``; in
continuous time it is ``1/2 E int (u - u*)'R(u - u*) dt`` (completion of squares).

Euler-Maruyama at ``dt`` with the left-point cost ``sum_i 1/2(z_i'Q_z z_i + u_i'Ru_i)dt``
(the discrete Riccati recursion, exact for the discrete problem): with
``Phi = I + A_i dt``, ``c = b_i dt``, ``H = R + dt B'Pi_{i+1}B``,

.. math::

    G_i = H^{-1}B'\\Pi_{i+1}\\Phi, \\quad g_i = H^{-1}B'(\\Pi_{i+1}c + s_{i+1}),\\\\
    \\Pi_i = Q_z dt + \\Phi'\\Pi_{i+1}\\Phi - dt\\,\\Phi'\\Pi_{i+1}BH^{-1}B'\\Pi_{i+1}\\Phi,\\quad
    s_i = (\\Phi - dt\\,BG_i)'(\\Pi_{i+1}c + s_{i+1}),\\\\
    r_i = r_{i+1} + \\tfrac12 c'\\Pi_{i+1}c + s_{i+1}'c + \\tfrac12 dt\\,tr(\\Pi_{i+1}\\Sigma_w)
          - \\tfrac12 dt\\,(\\Pi_{i+1}c + s_{i+1})'BH^{-1}B'(\\Pi_{i+1}c + s_{i+1}).

In both, the optimal expected cost is ``1/2 mu0'Pi_0 mu0 + 1/2 tr(Pi_0 P0) + s_0'mu0 + r_0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._ivp import integrate
from ..errors import SolverError

RTOL = 1e-11
_BLOWUP = 1e14


@dataclass(frozen=True)
class LQSolution:
    """Value and optimal feedback of one LQ problem.

    ``feedback(t)`` returns ``(G, g)`` of shapes ``(nt, m, ns)`` and ``(nt, m)``; for the
    Euler solution it is defined on the grid (``G[i]`` acts on ``[t_i, t_{i+1})``).
    """

    value: float
    Pi0: np.ndarray
    s0: np.ndarray
    r0: float
    feedback: object
    nfev: int
    times: np.ndarray | None = None
    G: np.ndarray | None = None
    g: np.ndarray | None = None
    H: np.ndarray | None = None


def _value(Pi0, s0, r0, mu0, P0):
    return float(0.5 * mu0 @ Pi0 @ mu0 + 0.5 * np.sum(Pi0 * P0) + s0 @ mu0 + r0)


def solve_continuous(drift, B, Qz, R, QzT, Sigma_w, T, mu0, P0, *, what="LQ Riccati equation", varying=None,
                     breakpoints=()) -> LQSolution:
    """Continuous-time LQ; ``drift(t)`` returns ``(A(t), b(t))``.

    ``varying(t)``, if given, returns ``(B, Qz, R, Sigma_w)`` at ``t`` (time-varying
    coefficients, the arguments of those names are then their values at 0); the integration
    restarts at ``breakpoints``.
    """
    ns, m = B.shape
    Rinv_Bt = np.linalg.solve(R, B.T)
    Gm = B @ Rinv_Bt

    def rhs(t, y):
        A, b = drift(t)
        if varying is not None:
            B_t, Qz_t, R_t, Sw_t = varying(t)
            Gm_t = B_t @ np.linalg.solve(R_t, B_t.T)
        else:
            Qz_t, Sw_t, Gm_t = Qz, Sigma_w, Gm
        Pi = y[: ns * ns].reshape(ns, ns)
        s = y[ns * ns: ns * ns + ns]
        PA = Pi @ A
        dPi = PA + PA.T - Pi @ Gm_t @ Pi + Qz_t
        ds = (A - Gm_t @ Pi).T @ s + Pi @ b
        dr = 0.5 * np.sum(Pi * Sw_t) + s @ b - 0.5 * s @ Gm_t @ s
        return -np.concatenate([dPi.ravel(), ds, [dr]])

    def blowup(t, y):
        return _BLOWUP * scale - np.max(np.abs(y))

    blowup.terminal = True
    scale = max(1.0, float(np.max(np.abs(QzT))), float(np.max(np.abs(Qz))) * T)
    yT = np.concatenate([QzT.ravel(), np.zeros(ns + 1)])
    sol = integrate(rhs, (T, 0.0), yT, what=what, method="DOP853", rtol=RTOL, atol=RTOL * scale,
                    dense_output=True, events=blowup, breakpoints=breakpoints)
    if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
        raise SolverError(f"{what} failed or blew up near t={sol.t[-1]:.6g}: {sol.message}")
    y0 = sol.y[:, -1]
    Pi0 = y0[: ns * ns].reshape(ns, ns)
    Pi0 = 0.5 * (Pi0 + Pi0.T)
    s0 = y0[ns * ns: ns * ns + ns]
    r0 = float(y0[-1])
    dense = sol.sol

    def feedback(t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        y = dense(t)
        Pi = np.moveaxis(y[: ns * ns], -1, 0).reshape(-1, ns, ns)
        s = y[ns * ns: ns * ns + ns].T
        if varying is not None:
            RB = np.array([np.linalg.solve(v[2], v[0].T) for v in map(varying, t)])
            return RB @ Pi, np.einsum("kij,kj->ki", RB, s)
        return Rinv_Bt @ Pi, s @ Rinv_Bt.T

    return LQSolution(value=_value(Pi0, s0, r0, mu0, P0), Pi0=Pi0, s0=s0, r0=r0,
                      feedback=feedback, nfev=int(sol.nfev))


def solve_euler(A_grid, b_grid, B, Qz, R, QzT, Sigma_w, dt, mu0, P0) -> LQSolution:
    """Exact LQ of the Euler-Maruyama scheme; ``A_grid`` (K, ns, ns), ``b_grid`` (K, ns); ``B, Qz, R,
    Sigma_w`` are matrices or (time-varying coefficients) stacks over the K steps, all of them."""
    steps, ns, _ = A_grid.shape
    m = B.shape[-1]
    I = np.eye(ns)
    Pi = np.array(QzT, dtype=float)
    s = np.zeros(ns)
    r = 0.0
    G = np.empty((steps, m, ns))
    g = np.empty((steps, m))
    Hs = np.empty((steps, m, m))
    stacks = [np.asarray(X) for X in (B, Qz, R, Sigma_w)]
    varying = stacks[0].ndim == 3
    for i in range(steps - 1, -1, -1):
        if varying:   # time-varying coefficients: stacks over the steps (left points)
            B, Qz, R, Sigma_w = (X[i] for X in stacks)
        Phi = I + dt * A_grid[i]
        c = dt * b_grid[i]
        PB = Pi @ B
        H = R + dt * B.T @ PB
        q = Pi @ c + s
        Gi = np.linalg.solve(H, PB.T @ Phi)
        gi = np.linalg.solve(H, B.T @ q)
        r = r + 0.5 * c @ Pi @ c + s @ c + 0.5 * dt * np.sum(Pi * Sigma_w) - 0.5 * dt * (B.T @ q) @ gi
        s = (Phi - dt * B @ Gi).T @ q
        Pi = Qz * dt + Phi.T @ Pi @ Phi - dt * (Phi.T @ PB) @ Gi
        Pi = 0.5 * (Pi + Pi.T)
        G[i], g[i], Hs[i] = Gi, gi, H
    times = np.arange(steps + 1) * dt

    def feedback(t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        idx = np.clip(np.rint(t / dt).astype(np.int64), 0, steps - 1)
        return G[idx], g[idx]

    return LQSolution(value=_value(Pi, s, r, mu0, P0), Pi0=Pi, s0=s, r0=float(r),
                      feedback=feedback, nfev=steps, times=times, G=G, g=g, H=Hs)
