"""Exact first and second moments, and exact expected costs, of the N-agent system.

All N agents follow the population policy ``u^k = -K x^k - L xbar^{-k} - k``, except that
agent 0 may follow a deviator policy ``(K_0, L_0, k_0)``. Because the others are
exchangeable, the law of the whole system is carried by three small Gaussian processes
(see :mod:`beamswarm.exact._coupled` and docs/finite_n.md):

.. math::

    \\xi = (x^0, \\bar x^{-0}) \\in R^{2n}, \\qquad y^i = x^i - \\bar x^{-0} \\in R^n
    \\ (\\text{one generic } i \\ge 1),

whose means and covariances solve linear equations of a size that does not depend on
``N``: ``N`` enters only through ``eps = 1/(N-1)``, so ``N = 10``, ``N = 10**9`` and
``N = inf`` cost the same.

Two versions:

``continuous``
    ``mu' = calA mu + b``, ``P' = calA P + P calA' + Sigma_w``,
    ``Y' = A_y Y + Y A_y' + (1-eps) DD'`` and the cost rates, integrated with DOP853 at
    tight tolerances;
``euler``
    the exact expectation of the Euler-Maruyama estimator at ``dt = T/steps``: the
    recursion ``mu_{i+1} = (I + calA_i dt) mu_i + b_i dt``,
    ``P_{i+1} = (I + calA_i dt) P_i (I + calA_i dt)' + Sigma_w dt`` with gains at
    ``t_i = i dt``, and the left-point cost ``sum_{i<K} E c(t_i) dt + E c_T(t_K)``, the
    same quadrature the Monte Carlo engine applies. Monte Carlo at the same ``steps`` is
    unbiased for these numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import budget
from .._ivp import integrate
from ..errors import ModelError, SolverError
from ..policy import AffinePolicy, resolve_policy
from ..tables import LongTable, output_names
from ._coupled import Coupled
from ._gains import evaluator
from ..model.timevar import breakpoints, frozen, is_time_varying

METHODS = ("continuous", "euler")
RTOL = 1e-11


def as_policy(model, policy, n_agents=None) -> AffinePolicy:
    """Accept an :class:`AffinePolicy` or a policy name (``n_agents`` for the N-player Nash ones)."""
    return resolve_policy(model, policy, n_agents=n_agents)


def check_steps(steps) -> int:
    try:
        K = int(steps)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"steps: expected a positive integer, got {steps!r}") from exc
    if K != steps or K < 1:
        raise ModelError(f"steps: expected a positive integer, got {steps!r}")
    return K


@dataclass(frozen=True)
class ExactCost:
    """Exact moments and expected costs of the N-agent system.

    Attributes
    ----------
    J_population : float
        Expected per-agent average cost ``(1/N) sum_k J^k``.
    J_agent0, J_others : float
        Expected cost of agent 0 and of any one of the other agents.
    times : ndarray (nt,)
        Output times (the Euler grid ``t_i = i dt`` for ``method="euler"``).
    mean, mean_cov : ndarray (nt, n), (nt, n, n)
        Mean and covariance of the empirical mean ``xbar_t = (1/N) sum_k x^k_t``.
    eta : ndarray (nt, n)
        Mean field limit of the mean under the population policy (``N = inf``, no
        deviator), computed by the same scheme: ``eta' = (Abar + Gbar) eta - B k``.
    mean_error : ndarray (nt,)
        ``E |xbar_t - eta_t|^2 = |E xbar_t - eta_t|^2 + tr Cov(xbar_t)``.
    agent0_mean : ndarray (nt, n)
        ``E x^0_t``.
    theta_mean, theta_msq : ndarray (nt, p), (nt,)
        Tracking error ``theta = C x``: per-agent averages of ``E theta^k_t`` and
        ``E |theta^k_t|^2``.
    theta_mean_agent0, theta_msq_agent0 : ndarray
        The same for agent 0.
    attenuation, attenuation_agent0 : ndarray (nt,)
        ``E exp(-2|theta|^2/divergence^2)`` (per-agent average, agent 0), exact for the
        Gaussian ``theta``: ``det(I + 2a Sigma)^{-1/2} exp(-a mu'(I + 2a Sigma)^{-1} mu)``,
        ``a = 2/divergence^2``.
    method : str
        ``"continuous"`` or ``"euler"``.
    n_agents : float
        ``N`` (may be ``inf``).
    steps : int or None
        Euler steps ``K`` (None for the continuous method).
    n_unknowns : int
        Number of scalar unknowns propagated; independent of ``N``.
    nfev : int
        Right-hand side evaluations (continuous) or steps (euler).
    xi_mean, xi_cov : ndarray (nt, 2n), (nt, 2n, 2n)
        Mean and covariance of ``xi = (x^0, xbar^{-0})``, agent 0 and the others' mean.
    deviation_cov : ndarray (nt, n, n)
        Covariance ``Y`` of one other agent's deviation ``x^i - xbar^{-0}`` (its mean is 0).
    state_names : tuple of str
        The model's state names (components of ``mean``, ``eta``, ``agent0_mean``).

    A failed integration raises :class:`~beamswarm.errors.SolverError`: a returned result
    is always a solved one (hence no ``success`` field).
    """

    J_population: float
    J_agent0: float
    J_others: float
    times: np.ndarray
    mean: np.ndarray
    mean_cov: np.ndarray
    eta: np.ndarray
    mean_error: np.ndarray
    agent0_mean: np.ndarray
    theta_mean: np.ndarray
    theta_msq: np.ndarray
    theta_mean_agent0: np.ndarray
    theta_msq_agent0: np.ndarray
    attenuation: np.ndarray
    attenuation_agent0: np.ndarray
    method: str
    n_agents: float
    steps: int | None
    policy: str
    deviator: str | None
    n_unknowns: int
    nfev: int
    xi_mean: np.ndarray = field(repr=False)
    xi_cov: np.ndarray = field(repr=False)
    deviation_cov: np.ndarray = field(repr=False)
    state_names: tuple = ()

    def plot(self, ax=None, **kw):
        """Exact mean of the empirical mean with its band (:func:`beamswarm.plotting.plot_exact`)."""
        from ..plotting import plot_exact

        return plot_exact(self, ax, **kw)

    def to_pandas(self):
        """Long table (:data:`beamswarm.tables.LONG_COLUMNS`).

        Scalars ``J_population``, ``J_agent0``, ``J_others``; series on :attr:`times`:
        ``mean``, ``eta``, ``agent0_mean`` by state name, ``theta_mean`` and
        ``theta_mean_agent0`` by output name (``theta1 ..``), and ``mean_error``,
        ``theta_msq``, ``theta_msq_agent0``, ``attenuation``, ``attenuation_agent0``
        (component ``""``). ``attrs``: ``method``, ``n_agents``, ``steps``, ``policy``,
        ``deviator``.
        """
        names = self.state_names
        outputs = output_names(self.theta_mean.shape[1])
        table = LongTable().scalars({q: getattr(self, q) for q in ("J_population", "J_agent0", "J_others")})
        for q in ("mean", "eta", "agent0_mean"):
            table.series(q, self.times, getattr(self, q), names)
        for q in ("theta_mean", "theta_mean_agent0"):
            table.series(q, self.times, getattr(self, q), outputs)
        for q in ("mean_error", "theta_msq", "theta_msq_agent0", "attenuation", "attenuation_agent0"):
            table.series(q, self.times, getattr(self, q))
        return table.frame(method=self.method, n_agents=self.n_agents, steps=self.steps, policy=self.policy,
                           deviator=self.deviator)


# ------------------------------------------------------------------ shared pieces
def _w(a):
    """A writable contiguous float copy (one numba signature for model and work arrays)."""
    return np.array(a, dtype=float, order="C")


def gaussian_attenuation(a, mu, Sigma):
    """``E exp(-a |theta|^2)`` for ``theta ~ N(mu, Sigma)``, stacked over time."""
    p = mu.shape[-1]
    Mmat = np.eye(p) + 2.0 * a * Sigma
    sol = np.linalg.solve(Mmat, mu[..., None])[..., 0]
    return np.linalg.det(Mmat) ** -0.5 * np.exp(-a * np.einsum("ti,ti->t", mu, sol))


def _assemble(model, cp: Coupled, times, mu, P, Y, eta, J0, J1, **info) -> ExactCost:
    n = model.n
    C = model.C
    w0 = cp.w0
    mean = mu @ cp.M_bar.T
    mean_cov = np.einsum("ij,tjk,lk->til", cp.M_bar, P, cp.M_bar)
    mean_error = np.sum((mean - eta) ** 2, axis=1) + np.trace(mean_cov, axis1=1, axis2=2)
    x0m, om = mu[:, :n], mu[:, n:]
    cov0 = P[:, :n, :n]
    cov1 = P[:, n:, n:] + Y
    th0, th1 = x0m @ C.T, om @ C.T
    S0 = np.einsum("ij,tjk,lk->til", C, cov0, C)
    S1 = np.einsum("ij,tjk,lk->til", C, cov1, C)
    msq0 = np.sum(th0 ** 2, axis=1) + np.trace(S0, axis1=1, axis2=2)
    msq1 = np.sum(th1 ** 2, axis=1) + np.trace(S1, axis1=1, axis2=2)
    a = model.power_rate
    att0 = gaussian_attenuation(a, th0, S0)
    att1 = gaussian_attenuation(a, th1, S1)
    theta_mean = w0 * th0 + (1.0 - w0) * th1
    theta_msq = w0 * msq0 + (1.0 - w0) * msq1
    attenuation = w0 * att0 + (1.0 - w0) * att1
    for arr in (mean, mean_cov, eta, mean_error, x0m, th0, msq0, att0, theta_mean, theta_msq, attenuation, mu, P, Y):
        arr.setflags(write=False)
    return ExactCost(
        J_population=float(w0 * J0 + (1.0 - w0) * J1), J_agent0=float(J0), J_others=float(J1),
        times=times, mean=mean, mean_cov=mean_cov, eta=eta, mean_error=mean_error,
        agent0_mean=x0m, theta_mean=theta_mean, theta_msq=theta_msq,
        theta_mean_agent0=th0, theta_msq_agent0=msq0, attenuation=attenuation, attenuation_agent0=att0,
        xi_mean=mu, xi_cov=P, deviation_cov=Y, state_names=tuple(model.state_names), **info,
    )


# ------------------------------------------------------------------ continuous time
def moment_scales(model, *, noise: float, weight: float):
    """Absolute scales of the moment equations' blocks (their ``atol`` is ``RTOL`` times these):
    the mean ``~ |x0|``, the covariances ``~ |Sigma0| + |noise rate| T``, the cost integrals
    ``~ |x0|^2 |weight| T``, each at least 1."""
    xs = max(1.0, float(np.max(np.abs(model.x0))))
    ps = max(1.0, float(np.max(np.abs(model.Sigma0))), noise * model.T)
    js = max(1.0, xs * xs * weight * model.T)
    return xs, ps, js


def _continuous(model, cp: Coupled, pop, dev, times) -> ExactCost:
    from . import _kernels as _k

    n, T = model.n, model.T
    n2 = 2 * n
    gp = evaluator(pop, T)
    gd = gp if dev is None else evaluator(dev, T)
    sl_mu = slice(0, n2)
    sl_P = slice(n2, n2 + n2 * n2)
    sl_Y = slice(sl_P.stop, sl_P.stop + n * n)
    sl_eta = slice(sl_Y.stop, sl_Y.stop + n)
    size = sl_eta.stop + 2

    tv = is_time_varying(model)
    if not tv:
        A, Gam, B, R = _w(model.A), _w(model.Gamma), _w(model.B), _w(model.R)
        W, Sw, sy = cp.W, cp.Sigma_w, cp.sigma_y
    M_xi, M_y, eps = cp.M_xi, cp.M_y, cp.eps

    def rhs(t, y):
        K, L, k = gp(t)
        K0, L0, k0 = (K, L, k) if gd is gp else gd(t)
        out = np.empty(size)
        if tv:   # the coefficients at the integrator's time t
            m_t = frozen(model, t)
            c_t = cp.at(m_t)
            A_, Gam_, B_, R_ = _w(m_t.A), _w(m_t.Gamma), _w(m_t.B), _w(m_t.R)
            W_, Sw_, sy_ = c_t.W, c_t.Sigma_w, c_t.sigma_y
        else:
            A_, Gam_, B_, R_, W_, Sw_, sy_ = A, Gam, B, R, W, Sw, sy
        _k.moment_rhs(
            A_, B_, Gam_, R_, W_, M_xi, M_y, Sw_, sy_, eps,
            y[sl_mu], y[sl_P].reshape(n2, n2), y[sl_Y].reshape(n, n), y[sl_eta],
            K, L, k, K0, L0, k0, out,
        )
        return out

    y0 = np.concatenate([cp.mu0, cp.P0.ravel(), cp.Y0.ravel(), model.x0, [0.0, 0.0]])
    # scales: the largest blocks over the breakpoints (interpolation stays between them)
    cps = [cp.at(frozen(model, t)) for t in breakpoints(model)] if tv else [cp]
    xs, ps, js = moment_scales(model, noise=max(float(np.max(np.abs(c.Sigma_w), initial=0.0)) for c in cps),
                               weight=max(float(np.max(np.abs(c.W))) for c in cps))
    atol = np.empty(size)
    atol[sl_mu] = xs
    atol[sl_P] = ps
    atol[sl_Y] = ps
    atol[sl_eta] = xs
    atol[-2:] = js
    sol = integrate(rhs, (0.0, T), y0, what="exact moment equations", method="DOP853", rtol=RTOL,
                    atol=RTOL * atol, dense_output=True, breakpoints=breakpoints(model))
    if not sol.success or not np.all(np.isfinite(sol.y[:, -1])):
        raise SolverError(f"exact moment equations failed: {sol.message}")
    Yt = sol.sol(times).T
    yT = sol.y[:, -1]
    mu = Yt[:, sl_mu]
    P = Yt[:, sl_P].reshape(-1, n2, n2)
    P = 0.5 * (P + np.swapaxes(P, 1, 2))
    Yc = Yt[:, sl_Y].reshape(-1, n, n)
    Yc = 0.5 * (Yc + np.swapaxes(Yc, 1, 2))
    eta = Yt[:, sl_eta]
    PT = yT[sl_P].reshape(n2, n2)
    YT = yT[sl_Y].reshape(n, n)
    t0, t1 = _k.terminal_costs(cp.W_T, cp.M_xi, cp.M_y, yT[sl_mu], 0.5 * (PT + PT.T), 0.5 * (YT + YT.T))
    return _assemble(
        model, cp, times, mu, P, Yc, eta, yT[-2] + t0, yT[-1] + t1,
        method="continuous", n_agents=cp.N, steps=None, policy=pop.name,
        deviator=None if dev is None else dev.name, n_unknowns=size, nfev=int(sol.nfev),
    )


# ------------------------------------------------------------------ Euler-Maruyama
def _euler(model, cp: Coupled, pop, dev, steps: int) -> ExactCost:
    from . import _kernels as _k

    n, T = model.n, model.T
    n2 = 2 * n
    # the moments on the whole grid, the gains twice and the outputs assembled from them
    budget.check("the exact Euler moments", {"steps": 8 * (steps + 1) * (3 * (n2 + n2 * n2 + n * n) + 6 * model.m * n)},
                 {"steps": steps})
    dt = T / steps
    times = np.arange(steps + 1) * dt
    Kp, Lp, kp = (_w(g) for g in pop.sample(times[:-1]))
    if dev is None:
        Kd, Ld, kd = Kp, Lp, kp
    else:
        Kd, Ld, kd = (_w(g) for g in dev.sample(times[:-1]))
    mu = np.empty((steps + 1, n2))
    P = np.empty((steps + 1, n2, n2))
    Y = np.empty((steps + 1, n, n))
    eta = np.empty((steps + 1, n))
    mu[0], P[0], Y[0], eta[0] = cp.mu0, cp.P0, cp.Y0, model.x0
    J = np.zeros(2)
    if is_time_varying(model):   # the coefficients at the left point t_i of each step, like the gains
        ms = [frozen(model, t) for t in times[:-1]]
        cs = [cp.at(m) for m in ms]
        stacks = [_w([getattr(m, f) for m in ms]) for f in ("A", "B", "Gamma", "R")]
        stacks += [_w([getattr(c, f) for c in cs]) for f in ("W", "Sigma_w", "sigma_y")]
    else:
        stacks = [_w(model.A)[None], _w(model.B)[None], _w(model.Gamma)[None], _w(model.R)[None], cp.W[None], cp.Sigma_w[None],
                  cp.sigma_y[None]]
    A_s, B_s, G_s, R_s, W_s, Sw_s, sy_s = stacks
    _k.euler_moments(
        A_s, B_s, G_s, R_s, W_s, cp.M_xi, cp.M_y, Sw_s, sy_s, cp.eps, dt,
        Kp, Lp, kp, Kd, Ld, kd, mu, P, Y, eta, J,
    )
    t0, t1 = _k.terminal_costs(cp.W_T, cp.M_xi, cp.M_y, mu[-1], P[-1], Y[-1])
    J0, J1 = J
    size = n2 + n2 * n2 + n * n + n + 2
    return _assemble(
        model, cp, times, mu, P, Y, eta, J0 + t0, J1 + t1,
        method="euler", n_agents=cp.N, steps=steps, policy=pop.name,
        deviator=None if dev is None else dev.name, n_unknowns=size, nfev=steps,
    )


def exact_cost(model, policy, *, n_agents, deviator=None, steps=None, times=None) -> ExactCost:
    """Exact moments and expected costs of the N-agent system under affine feedback.

    Agents ``1..N-1`` use ``policy``, agent 0 uses ``deviator`` (default: ``policy``).
    The cost of agent k is

    .. math::

        J^k = \\tfrac12 E\\Big[\\int_0^T x'Qx + u'Ru + (x - S\\bar x^{-k})'\\bar Q
              (x - S\\bar x^{-k})dt + x_T'Q_Tx_T + (x_T - S_T\\bar x^{-k}_T)'\\bar Q_T
              (x_T - S_T\\bar x^{-k}_T)\\Big],

    computed from the exact Gaussian moments of ``xi = (x^0, xbar^{-0})`` and of one
    deviation ``y^i = x^i - xbar^{-0}``: ``E c = tr(W E[zz']) + 2 w'E z + k'Rk`` with
    ``z = (x^k, xbar^{-k})`` a linear map of ``(xi, y^i)``.

    Parameters
    ----------
    model : LQModel
    policy : AffinePolicy or str
        The population policy (or a name from :data:`beamswarm.policy.POLICIES`).
    n_agents : int or inf
        ``N >= 2``; ``math.inf`` gives the mean field limit (same cost of computation).
    deviator : AffinePolicy or str, optional
        Agent 0's policy.
    steps : int, optional
        If given, the exact expectation of the Euler-Maruyama estimator with
        ``dt = T/steps`` (left-point running cost); otherwise continuous time.
    times : array_like, optional
        Output times of the continuous method (default 201 points on ``[0, T]``).

    Returns
    -------
    ExactCost
    """
    pop = as_policy(model, policy, n_agents)
    dev = None if deviator is None else as_policy(model, deviator, n_agents)
    cp = Coupled.build(model, n_agents)
    if steps is not None:
        if times is not None:
            raise ModelError("times: the Euler method reports on its own grid t_i = i T/steps; leave times out")
        return _euler(model, cp, pop, dev, check_steps(steps))
    t = np.linspace(0.0, model.T, 201) if times is None else np.asarray(times, dtype=float).reshape(-1)
    if t.size == 0 or t.min() < 0.0 or t.max() > model.T:
        raise ModelError(f"times: expected times in [0, {model.T:g}]")
    return _continuous(model, cp, pop, dev, t)
