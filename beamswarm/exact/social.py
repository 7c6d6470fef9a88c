"""The finite-N social optimum and the price of anarchy at finite N.

A planner chooses all N controls (any adapted, full-information feedback) to minimise the
per-agent average cost ``(1/N) sum_k J^k``. With the empirical mean ``m = (1/N) sum_k x^k``,
deviations ``y^k = x^k - m`` (``sum_k y^k = 0``), ``u^k = ubar + v^k`` and
``eps = 1/(N-1)``, the leave-one-out mean is ``xbar^{-k} = m - eps y^k`` and the problem
splits exactly into a mean problem and N identical deviation problems:

.. math::

    dm = ((A + \\Gamma)m + B\\bar u)dt + \\text{noise}(DD'/N + D_0D_0'),\\quad
    \\text{weight } Q_m = Q + (I-S)'\\bar Q(I-S),

    dy^k = ((A - \\epsilon\\Gamma)y^k + Bv^k)dt + \\text{noise}((1 - 1/N)DD'),\\quad
    \\text{weight } Q_y = Q + (I + \\epsilon S)'\\bar Q(I + \\epsilon S),

(terminal weights alike with ``S_T``, ``Qbar_T``), because the cross terms average out:
``(1/N) sum_k c^k = c_m(m, ubar) + (1/N) sum_k c_y(y^k, v^k)``. The per-mode optimum
``v^k = -R^{-1}B'P_y y^k`` meets ``sum_k v^k = 0`` by itself, so the optimum is

.. math::

    u^k = -R^{-1}B'\\big(P_y x^k + (\\Pi - P_y) m\\big),\\qquad
    J^N_{soc} = V_m + V_y,

i.e. the policy ``K = R^{-1}B'(P_y + (Pi - P_y)/N)``, ``L = R^{-1}B'(Pi - P_y)(1 - 1/N)``,
``k = 0``. As ``N -> inf``: ``P_y -> phi`` and the policy becomes ``mfc-feedback``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..meanfield.poa import PriceOfAnarchy
from ..policy import AffinePolicy
from ..tables import LongTable
from . import _lq
from ._coupled import agent_fractions
from .moments import as_policy, check_steps, exact_cost


@dataclass(frozen=True)
class SocialOptimum:
    """The cooperative optimum of the N-agent problem.

    Attributes
    ----------
    J : float
        Optimal per-agent average cost ``J^N_soc = J_mean + J_deviation``.
    J_mean, J_deviation : float
        Values of the mean problem and of one deviation problem.
    policy : AffinePolicy
        The optimal exchangeable feedback ``u^k = -K x^k - L xbar^{-k}`` (piecewise
        constant on the grid for ``method="euler"``).
    n_agents : float
    method : str
        ``"continuous"`` or ``"euler"``.
    steps : int or None
    nfev : int

    A failed Riccati integration raises :class:`~beamswarm.errors.SolverError`: a returned
    result is always a solved one (hence no ``success`` field).
    """

    J: float
    J_mean: float
    J_deviation: float
    policy: AffinePolicy
    n_agents: float
    method: str
    steps: int | None
    nfev: int

    def to_pandas(self):
        """Long table (:data:`beamswarm.tables.LONG_COLUMNS`): scalars ``J``, ``J_mean``,
        ``J_deviation``. ``attrs``: ``policy`` (the optimum's name), ``n_agents``, ``method``,
        ``steps``."""
        table = LongTable().scalars({q: getattr(self, q) for q in ("J", "J_mean", "J_deviation")})
        return table.frame(policy=self.policy.name, n_agents=self.n_agents, method=self.method, steps=self.steps)


def _problems(model, N, eps, w0):
    n = model.n
    I = np.eye(n)
    DD = model.D @ model.D.T
    C0 = model.D0 @ model.D0.T
    Qb, QbT, S, ST = model.Qbar, model.Qbar_T, model.S, model.S_T
    mean = dict(
        A=model.A + model.Gamma, Qz=model.Q + (I - S).T @ Qb @ (I - S),
        QzT=model.Q_T + (I - ST).T @ QbT @ (I - ST), Sigma_w=w0 * DD + C0,
        mu0=np.array(model.x0), P0=w0 * model.Sigma0,
    )
    dev = dict(
        A=model.A - eps * model.Gamma, Qz=model.Q + (I + eps * S).T @ Qb @ (I + eps * S),
        QzT=model.Q_T + (I + eps * ST).T @ QbT @ (I + eps * ST), Sigma_w=(1.0 - w0) * DD,
        mu0=np.zeros(n), P0=(1.0 - w0) * model.Sigma0,
    )
    return mean, dev


def social_optimum(model, *, n_agents, steps=None) -> SocialOptimum:
    """Exact finite-N social optimum (cooperative N-agent LQ problem).

    Parameters
    ----------
    model : LQModel
    n_agents : int or inf
    steps : int, optional
        Solve the Euler-Maruyama problem at ``dt = T/steps`` exactly (discrete Riccati
        recursions, left-point cost) instead of continuous time.

    Returns
    -------
    SocialOptimum
    """
    N, eps, w0 = agent_fractions(n_agents)
    mean, dev = _problems(model, N, eps, w0)
    B, R, T = np.asarray(model.B), np.asarray(model.R), model.T
    sols = []
    if steps is None:
        for prob in (mean, dev):
            A = prob.pop("A")
            b = np.zeros(model.n)
            sols.append(_lq.solve_continuous(lambda t, A=A: (A, b), B=B, R=R, T=T,
                                             what="social Riccati equation", **prob))

        method = "continuous"
    else:
        K_steps = check_steps(steps)
        dt = T / K_steps
        for prob in (mean, dev):
            A = prob.pop("A")
            sols.append(_lq.solve_euler(np.broadcast_to(A, (K_steps,) + A.shape), np.zeros((K_steps, model.n)),
                                        B=B, R=R, dt=dt, **prob))

        method = "euler"

    def gains(t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        Gm, _ = sols[0].feedback(t)
        Gy, _ = sols[1].feedback(t)
        K = Gy + w0 * (Gm - Gy)
        L = (1.0 - w0) * (Gm - Gy)
        return K, L, np.zeros((K.shape[0], model.m))

    policy = AffinePolicy(name=f"social-optimum(N={N:g}, {method})", gains=gains, m=model.m, n=model.n)
    Jm, Jy = sols[0].value, sols[1].value
    return SocialOptimum(J=Jm + Jy, J_mean=Jm, J_deviation=Jy, policy=policy, n_agents=N, method=method,
                         steps=steps, nfev=sols[0].nfev + sols[1].nfev)


def price_of_anarchy(model, policy="mfg", *, n_agents, steps=None) -> PriceOfAnarchy:
    """``PoA_N = J^N(policy) / J^N_soc`` (continuous, or Euler at ``steps``).

    Returns
    -------
    PriceOfAnarchy
        The same type as the mean field limit's :func:`beamswarm.meanfield.price_of_anarchy`:
        ``J_policy = J^N(policy)`` (:func:`exact_cost`, per-agent average),
        ``J_social = J^N_soc`` (:func:`social_optimum`), ``n_agents = N``, ``method``
        ``"continuous"`` or ``"euler"``, with the two results in ``cost`` and ``social``.
    """
    pol = as_policy(model, policy)
    cost = exact_cost(model, pol, n_agents=n_agents, steps=steps)
    social = social_optimum(model, n_agents=n_agents, steps=steps)
    J = cost.J_population
    return PriceOfAnarchy(poa=J / social.J, J_policy=J, J_social=social.J, n_agents=social.n_agents, policy=pol.name,
                          method=social.method, steps=steps, success=True, message="exact (no iteration)",
                          cost=cost, social=social)
