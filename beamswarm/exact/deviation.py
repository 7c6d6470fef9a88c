"""Agent 0's exact best response at finite N, and the exploitability (epsilon-Nash gap).

Agents ``1..N-1`` keep the population policy ``u^i = -K x^i - L xbar^{-i} - k``. Agent 0's
cost involves only ``x^0`` and ``m = xbar^{-0}``, and ``xi = (x^0, m)`` is a closed
controlled linear system (the others' deviations from their mean sum to zero, so they do
not enter ``dm``; agent 0 acts on ``m`` through the others' leave-one-out means
``xbar^{-i} = m + eps (x^0 - m) - eps y^i``, ``eps = 1/(N-1)``):

.. math::

    d\\xi = (\\mathcal A_0(t)\\xi + \\mathcal B u^0 + b(t))dt + \\text{noise}(\\Sigma_w),\\quad
    \\mathcal A_0 = \\begin{pmatrix} A & \\Gamma \\\\ \\epsilon\\bar\\Gamma &
    \\bar A + (1-\\epsilon)\\bar\\Gamma \\end{pmatrix},\\
    \\mathcal B = \\begin{pmatrix} B \\\\ 0 \\end{pmatrix},\\
    b = \\begin{pmatrix} 0 \\\\ -Bk \\end{pmatrix},

with ``Abar = A - BK``, ``Gbar = Gamma - BL``, ``Sigma_w = [[DD' + D0D0', D0D0'],
[D0D0', eps DD' + D0D0']]`` and running weight ``xi' W xi``,
``W = [[Q + Qbar, -Qbar S], [-S'Qbar, S'Qbar S]]``. Its LQ solution
``u^0 = -R^{-1}B'(Pi_11 x^0 + Pi_12 xbar^{-0} + s_1)`` is optimal over all adapted controls
and is already of the policy form ``-K x - L xbar^{-0} - k``. The exploitability is

.. math::  \\epsilon_N = J^{0}_N(\\text{policy}) - \\min_{u^0} J^{0}_N(u^0) \\ge 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._ivp import integrate
from ..errors import SolverError
from ..policy import AffinePolicy
from ..tables import LongTable
from . import _lq
from ._coupled import Coupled
from ._gains import evaluator
from .moments import as_policy, check_steps, exact_cost
from ..model.timevar import breakpoints, frozen, is_time_varying


@dataclass(frozen=True)
class BestResponse:
    """Agent 0's best response to a population policy at finite N.

    Attributes
    ----------
    policy : AffinePolicy
        The best response ``u^0 = -K x^0 - L xbar^{-0} - k``, usable as the engine's
        ``deviator``. For ``method="euler"`` its gains are piecewise constant on the grid
        ``t_i = i T/steps`` and it is the best response of the Euler scheme at that step.
    J_best : float
        Agent 0's optimal expected cost (from the value function).
    J_conform : float
        Agent 0's expected cost when it follows the population policy, ``J^N(policy)``,
        from :func:`~beamswarm.exact.exact_cost`.
    epsilon : float
        The exploitability ``J_conform - J_best``, computed without cancellation by
        completing the square along the conforming dynamics:
        ``1/2 E int (u - u*)'R(u - u*) dt`` (continuous) or
        ``1/2 dt sum_i E (u_i - u*_i)'H_i(u_i - u*_i)`` (Euler); ``>= 0`` by construction.
    epsilon_difference : float
        ``J_conform - J_best`` itself: agrees with ``epsilon`` to solver tolerance (a check).
    population : str
        Name of the population policy.
    n_agents : float
    method : str
        ``"continuous"`` or ``"euler"``.
    steps : int or None
    nfev : int

    A failed Riccati or regret integration raises :class:`~beamswarm.errors.SolverError`:
    a returned result is always a solved one (hence no ``success`` field).
    """

    policy: AffinePolicy
    J_best: float
    J_conform: float
    epsilon: float
    epsilon_difference: float
    population: str
    n_agents: float
    method: str
    steps: int | None
    nfev: int

    def to_pandas(self):
        """Long table (:data:`beamswarm.tables.LONG_COLUMNS`): scalars ``J_best``, ``J_conform``,
        ``epsilon``, ``epsilon_difference``. ``attrs``: ``policy`` (the best response's
        name), ``population``, ``n_agents``, ``method``, ``steps``."""
        table = LongTable().scalars({q: getattr(self, q) for q in ("J_best", "J_conform", "epsilon",
                                                                      "epsilon_difference")})
        return table.frame(policy=self.policy.name, population=self.population, n_agents=self.n_agents,
                           method=self.method, steps=self.steps)


def _problem(model, cp: Coupled):
    n = model.n
    m0 = frozen(model, 0.0)
    return dict(B=cp.calB(m0), Qz=cp.W, R=np.asarray(m0.R), QzT=cp.W_T, Sigma_w=cp.Sigma_w,
                mu0=cp.mu0, P0=cp.P0), n


def _varying(model, cp: Coupled):
    """``t -> (calB, W, R, Sigma_w)`` at ``t`` for a time-varying model (None when constant)."""
    if not is_time_varying(model):
        return None

    def at(t):
        m_t = frozen(model, t)
        c_t = cp.at(m_t)
        return cp.calB(m_t), c_t.W, np.asarray(m_t.R), c_t.Sigma_w

    return at


def _regret_continuous(model, cp: Coupled, gains, feedback):
    """``1/2 E int (u - u*)'R(u - u*) dt`` along the conforming dynamics of ``xi``."""
    n2 = 2 * cp.n
    tv = is_time_varying(model)
    R = None if tv else np.asarray(model.R)

    def rhs(t, y):
        K, L, k = gains(t)
        G, g = feedback(t)
        m_t, c_t = (frozen(model, t), cp.at(frozen(model, t))) if tv else (model, cp)
        R_t = np.asarray(m_t.R) if tv else R
        calA, b, _ = c_t.drift(m_t, K, L, k, K, L, k)
        mu = y[:n2]
        P = y[n2:n2 + n2 * n2].reshape(n2, n2)
        dF = np.hstack([K, L]) - G[0]
        dk = k - g[0]
        RdF = R_t @ dF
        M2 = P + np.outer(mu, mu)
        rate = np.sum((dF.T @ RdF) * M2) + 2.0 * (dk @ RdF) @ mu + dk @ R_t @ dk
        AP = calA @ P
        return np.concatenate([calA @ mu + b, (AP + AP.T + c_t.Sigma_w).ravel(), [0.5 * rate]])

    y0 = np.concatenate([cp.mu0, cp.P0.ravel(), [0.0]])
    xs = max(1.0, float(np.max(np.abs(model.x0))))
    atol = np.full(y0.size, _lq.RTOL * xs)
    # The regret is a quadrature of a smooth integrand: let the moments choose the steps.
    # (Controlling it too would chase the 1e-11 seams of the gains' dense interpolants.)
    atol[-1] = np.inf
    sol = integrate(rhs, (0.0, model.T), y0, what="best-response regret integration", method="DOP853",
                    rtol=_lq.RTOL, atol=atol, breakpoints=breakpoints(model))
    if not sol.success:
        raise SolverError(f"best-response regret integration failed: {sol.message}")
    return float(sol.y[-1, -1]), int(sol.nfev)


def best_response(model, policy, *, n_agents, steps=None) -> BestResponse:
    """Agent 0's exact best response when the other ``N-1`` agents keep ``policy``.

    Parameters
    ----------
    model : LQModel
    policy : AffinePolicy or str
        Population policy (e.g. ``"mfg"`` or ``"mfg-feedback"``).
    n_agents : int or inf
    steps : int, optional
        Solve the Euler-Maruyama problem at ``dt = T/steps`` exactly (discrete Riccati
        recursion, left-point cost) instead of continuous time.

    Returns
    -------
    BestResponse
    """
    pop = as_policy(model, policy, n_agents)
    cp = Coupled.build(model, n_agents)
    kw, n = _problem(model, cp)
    m = model.m
    if steps is None:
        gains = evaluator(pop, model.T)

        def drift(t):
            K, L, k = gains(t)
            return cp.open_drift(frozen(model, t), K, L, k)

        sol = _lq.solve_continuous(drift, T=model.T, what="best-response Riccati equation",
                                   varying=_varying(model, cp), breakpoints=breakpoints(model), **kw)
        feedback = sol.feedback

        def br_gains(t):
            G, g = feedback(t)
            return G[:, :, :n], G[:, :, n:], g

        method = "continuous"
        conform = exact_cost(model, pop, n_agents=n_agents).J_agent0
        eps, nfev = _regret_continuous(model, cp, gains, feedback)
    else:
        K_steps = check_steps(steps)
        dt = model.T / K_steps
        t = np.arange(K_steps) * dt
        Kp, Lp, kp = pop.sample(t)
        A_grid = np.empty((K_steps, 2 * n, 2 * n))
        b_grid = np.empty((K_steps, 2 * n))
        for i in range(K_steps):
            A_grid[i], b_grid[i] = cp.open_drift(frozen(model, t[i]), Kp[i], Lp[i], kp[i])
        at = _varying(model, cp)
        if at is not None:   # the coefficients at the left point of each step, like the gains
            for name, stack in zip(("B", "Qz", "R", "Sigma_w"), zip(*(at(ti) for ti in t))):
                kw[name] = np.array(stack)
        sol = _lq.solve_euler(A_grid, b_grid, dt=dt, **kw)
        G, g = sol.G, sol.g
        Kb, Lb = np.ascontiguousarray(G[:, :, :n]), np.ascontiguousarray(G[:, :, n:])

        def br_gains(t):
            idx = np.clip(np.rint(np.asarray(t, dtype=float) / dt).astype(np.int64), 0, K_steps - 1)
            return Kb[idx], Lb[idx], g[idx]

        method = "euler"
        ex = exact_cost(model, pop, n_agents=n_agents, steps=K_steps)
        conform = ex.J_agent0
        mu, P = ex.xi_mean[:-1], ex.xi_cov[:-1]
        dF = np.concatenate([Kp, Lp], axis=2) - G
        dk = kp - g
        M2 = P + mu[:, :, None] * mu[:, None, :]
        H = sol.H
        quad = np.einsum("tai,tab,tbj,tji->t", dF, H, dF, M2)
        lin = 2.0 * np.einsum("ta,tab,tbj,tj->t", dk, H, dF, mu)
        const = np.einsum("ta,tab,tb->t", dk, H, dk)
        eps, nfev = 0.5 * dt * float(np.sum(quad + lin + const)), 0
    br = AffinePolicy(name=f"best-response({pop.name}, N={cp.N:g}, {method})", gains=br_gains, m=m, n=n)
    return BestResponse(
        policy=br, J_best=sol.value, J_conform=float(conform), epsilon=float(eps),
        epsilon_difference=float(conform - sol.value),
        population=pop.name, n_agents=cp.N, method=method, steps=steps, nfev=sol.nfev + nfev,
    )


def exploitability(model, policy, *, n_agents, steps=None) -> float:
    """``epsilon_N = J^N(policy) - J^N(best response)``: see :func:`best_response`."""
    return best_response(model, policy, n_agents=n_agents, steps=steps).epsilon
