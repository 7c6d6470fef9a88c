"""Two-way links: the joint Gaussian law of two agents' tracking errors and the link-up probability.

Transceiver ``k`` receives from ``j`` the power factor of ``j``'s pointing error (the paper's
eq. 2a: the beam of ``j`` misses ``k`` by ``theta^j``):

.. math::

    h^{k \\leftarrow j} = \\exp(-2|\\theta^j|^2/\\mathrm{div}^2), \\qquad
    h^{j \\leftarrow k} = \\exp(-2|\\theta^k|^2/\\mathrm{div}^2),

and the link is up when both directions are above ``tau``: ``|theta^k|^2 <= c`` and
``|theta^j|^2 <= c``, ``c = -div^2 ln(tau)/2``.

Joint law of a pair (complete graph)
------------------------------------
The exact theory carries ``xi = (x^0, xbar^{-0})`` with mean ``mu`` and covariance
``P = [[P_00, P_01], [P_10, P_11]]``, and one deviation ``y^i = x^i - xbar^{-0}`` (mean 0,
covariance ``Y``, independent of ``xi``). The ``N - 1`` deviations sum to zero and are
exchangeable, so ``0 = Var(sum_i y^i) = (N-1) Y + (N-1)(N-2) Cov(y^i, y^j)``:

.. math::  \\operatorname{Cov}(y^i, y^j) = -\\,Y/(N-2), \\qquad i \\ne j \\ge 1.

With ``x^i = xbar^{-0} + y^i``: ``Cov(x^0, x^i) = P_01`` and
``Cov(x^i, x^j) = P_11 - Y/(N-2)``; ``theta = C x``. Without a deviator the two agree
(exchangeability), which the tests check.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy import integrate, special

from ..errors import ModelError
from ._metrics import mean_power_factor, outage_threshold, power_factor

#: Largest Gauss-Legendre order per dimension of the ``p > 1`` link-up rule.
MAX_ORDER = 128


@dataclass(frozen=True)
class PairLaw:
    """The joint Gaussian law of ``(theta^k_t, theta^j_t)`` of two distinct agents.

    Attributes
    ----------
    times : ndarray (nt,)
    agents : tuple of int
        ``(k, j)``, agent indices in ``0 .. N-1`` (agent 0 is the deviator, if any).
    mean : ndarray (nt, 2p)
        ``(E theta^k, E theta^j)``.
    cov : ndarray (nt, 2p, 2p)
        ``[[Cov theta^k, Cov(theta^k, theta^j)], [., Cov theta^j]]``.
    n_agents : float
    deviator : str or None
    """

    times: np.ndarray
    agents: tuple
    mean: np.ndarray = field(repr=False)
    cov: np.ndarray = field(repr=False)
    n_agents: float
    deviator: str | None = None

    @property
    def p(self) -> int:
        return int(self.mean.shape[-1] // 2)

    @property
    def cross_cov(self) -> np.ndarray:
        """``Cov(theta^k_t, theta^j_t)``, ``(nt, p, p)``."""
        p = self.p
        return self.cov[:, :p, p:]


def deviation_pair_cov(exact) -> np.ndarray:
    """``Cov(y^i_t, y^j_t) = -Y_t/(N-2)`` of two distinct other agents' deviations, ``(nt, n, n)``.

    Zero at ``N = inf``; undefined for ``N = 2`` (there is one other agent).
    """
    N = exact.n_agents
    if not math.isinf(N) and N < 3:
        raise ModelError(f"agents: two distinct agents other than agent 0 need N >= 3, got N = {N:g}")
    Y = np.asarray(exact.deviation_cov, dtype=float)
    return np.zeros_like(Y) if math.isinf(N) else -Y / (N - 2)


def pair_law(model, exact, agents=(0, 1)) -> PairLaw:
    """The joint law of ``(theta^k, theta^j)`` at every time of an :class:`~beamswarm.exact.ExactCost`.

    Parameters
    ----------
    model : LQModel
    exact : ExactCost
    agents : (int, int)
        Two distinct agent indices ``k, j`` in ``0 .. N-1``.
    """
    k, j = (int(a) for a in agents)
    N = exact.n_agents
    if k == j or min(k, j) < 0 or (not math.isinf(N) and max(k, j) >= N):
        raise ModelError(f"agents: expected two distinct indices in 0 .. N-1 (N = {N:g}), got {agents!r}")
    n, C = model.n, np.asarray(model.C, dtype=float)
    mu, P, Y = exact.xi_mean, exact.xi_cov, exact.deviation_cov
    blk = {0: slice(0, n), 1: slice(n, 2 * n)}
    side = {a: (0 if a == 0 else 1) for a in (k, j)}
    cross = P[:, blk[side[k]], blk[side[j]]]
    if side[k] == 1 and side[j] == 1:
        cross = cross + deviation_pair_cov(exact)

    def own(a):
        b = blk[side[a]]
        return P[:, b, b] + (Y if side[a] == 1 else 0.0)

    Sx = np.block([[own(k), cross], [np.swapaxes(cross, 1, 2), own(j)]])
    C2 = np.kron(np.eye(2), C)
    mean = np.concatenate([mu[:, blk[side[k]]] @ C.T, mu[:, blk[side[j]]] @ C.T], axis=1)
    cov = np.einsum("ij,tjk,lk->til", C2, Sx, C2)
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    for arr in (mean, cov):
        arr.setflags(write=False)
    return PairLaw(times=exact.times, agents=(k, j), mean=mean, cov=cov, n_agents=N, deviator=exact.deviator)


def received_power_factors(theta_k, theta_j, divergence):
    """``(h^{k<-j}, h^{j<-k})``: the power at ``k`` attenuated by ``j``'s error and vice versa (eq. 2a)."""
    return power_factor(theta_j, divergence), power_factor(theta_k, divergence)


def pair_power_factor(mean, cov, divergence):
    """Exact ``E[h^{k<-j} h^{j<-k}] = E exp(-2(|theta^k|^2 + |theta^j|^2)/div^2)``.

    The round-trip factor: the Gaussian integral of :func:`mean_power_factor` on the stacked
    ``2p``-vector; ``pair_power_factor - E h^k E h^j`` is the covariance of the two directions'
    power factors, which the common noise (shared LoS) and the population mean make positive.
    """
    return mean_power_factor(mean, cov, divergence)


@dataclass(frozen=True)
class LinkUpProbability:
    """``P(h^{k<-j} >= tau and h^{j<-k} >= tau)`` for jointly Gaussian ``(theta^k, theta^j)``.

    Attributes
    ----------
    probability, abserr : float
    threshold : float
        ``c`` with ``h >= tau <=> |theta|^2 <= c``.
    method : str
        ``"quad"`` (``p = 1``), ``"gauss-legendre"`` (``p = 2``) or ``"deterministic"``.
    order : int
        Gauss-Legendre points per dimension (0 for the others).
    neval : int
    success : bool
    message : str
    """

    probability: float
    abserr: float
    threshold: float
    method: str
    order: int
    neval: int
    success: bool = True
    message: str = "converged"


def _interval(lo, hi):
    """``Phi(hi) - Phi(lo)`` for ``lo <= hi`` without cancellation in the upper tail."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    return np.where(lo > 0.0, special.ndtr(-lo) - special.ndtr(-hi), special.ndtr(hi) - special.ndtr(lo))


def _conditional(mean, cov, d):
    """Gaussian of the first ``d`` coordinates, and the last one given them: ``(mu_w, S_w, beta, mu_l, var_l)``."""
    mu_w, S_w = mean[:d], cov[:d, :d]
    s_lw = cov[d, :d]
    beta = np.linalg.solve(S_w, s_lw)
    return mu_w, S_w, beta, float(mean[d]), float(cov[d, d] - s_lw @ beta)


def _link_up_p1(m, S, r) -> LinkUpProbability:
    """``p = 1``: ``int_{-r}^{r} phi_k(x) P(|theta^j| <= r | theta^k = x) dx`` by QUADPACK."""
    mk, sk = float(m[0]), math.sqrt(S[0, 0])
    beta = S[0, 1] / S[0, 0]
    sc = math.sqrt(max(S[1, 1] - S[0, 1] * beta, 0.0))

    def f(x):
        mc = m[1] + beta * (x - mk)
        return math.exp(-0.5 * ((x - mk) / sk) ** 2) / (sk * math.sqrt(2 * math.pi)) * float(
            _interval((-r - mc) / sc, (r - mc) / sc))

    lo, hi = max(-r, mk - 40.0 * sk), min(r, mk + 40.0 * sk)   # the mass beyond 40 sd is below 1e-300
    if lo >= hi:
        return LinkUpProbability(0.0, 0.0, r * r, "quad", 0, 0)
    pts = [mk] if lo < mk < hi else None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", integrate.IntegrationWarning)
        val, err, info = integrate.quad(f, lo, hi, epsabs=1e-14, epsrel=1e-12, limit=200, points=pts,
                                        full_output=1)[:3]
    msgs = [str(c.message) for c in caught if issubclass(c.category, integrate.IntegrationWarning)]
    return LinkUpProbability(float(min(1.0, max(0.0, val))), float(err), r * r, "quad", 0, int(info["neval"]),
                             success=not msgs, message="; ".join(msgs) if msgs else "converged")


def _ball_nodes(u, rho):
    """Nested sine coordinates of the ball ``|x| <= rho``: ``x_1 = rho sin u_1``,
    ``x_2 = rho cos u_1 sin u_2``, ...; returns ``(x, jacobian, radius left)``."""
    xs, jac, left = [], np.ones_like(rho), rho
    for ui in u:
        xs.append(left * np.sin(ui))
        jac = jac * left * np.cos(ui)
        left = left * np.cos(ui)
    return xs, jac, left


def _link_up_gl(m, S, r, p, order, epsabs):
    """``p >= 2``: tensor Gauss-Legendre over the nested sine coordinates of both balls (``2p - 1``
    dimensions), the last coordinate of ``theta^j`` in closed form given the others; orders doubled
    until two successive rules agree to ``epsabs``."""
    d = 2 * p - 1
    mu_w, S_w, beta, mu_l, var_l = _conditional(m, S, d)
    Sw_inv = np.linalg.inv(S_w)
    norm = 1.0 / math.sqrt((2 * math.pi) ** d * np.linalg.det(S_w))
    sd_l = math.sqrt(var_l)

    def rule(n):
        z, w = np.polynomial.legendre.leggauss(n)
        u = 0.5 * math.pi * z
        grids = np.meshgrid(*([u] * d), indexing="ij", sparse=True)
        wts = np.ones(())
        for i in range(d):
            shape = [1] * d
            shape[i] = n
            wts = wts * (0.5 * math.pi * w).reshape(shape)
        rho = np.full((1,) * d, r)
        xk, jk, _ = _ball_nodes(grids[:p], rho)
        xj, jj, left = _ball_nodes(grids[p:], rho)
        x = [np.broadcast_to(a, (n,) * d) for a in xk + xj]
        dev = np.stack([a - mw for a, mw in zip(x, mu_w)], axis=-1)
        quad_form = np.einsum("...i,ij,...j->...", dev, Sw_inv, dev)
        mc = mu_l + dev @ beta
        inner = _interval((-left - mc) / sd_l, (left - mc) / sd_l)
        return float(np.sum(wts * jk * jj * norm * np.exp(-0.5 * quad_form) * inner)), n ** d

    prev, neval, n = None, 0, order
    while True:
        val, ne = rule(n)
        neval += ne
        if prev is not None and abs(val - prev) <= epsabs:
            return LinkUpProbability(float(min(1.0, max(0.0, val))), abs(val - prev), r * r, "gauss-legendre", n,
                                     neval)
        if 2 * n > MAX_ORDER:
            return LinkUpProbability(float(min(1.0, max(0.0, val))), abs(val - prev) if prev is not None else 1.0,
                                     r * r, "gauss-legendre", n, neval, success=False,
                                     message=f"no convergence to {epsabs:g} at {n} points per dimension "
                                             f"(last two rules differ by {abs(val - prev):.3g})")
        prev, n = val, 2 * n


def link_up_probability(mean, cov, *, divergence, tau, epsabs=1e-11, order=16) -> LinkUpProbability:
    """Exact ``P(|theta^k|^2 <= c, |theta^j|^2 <= c)``, ``c = -div^2 ln(tau)/2``, for a Gaussian pair.

    Parameters
    ----------
    mean : array_like (2p,)
        ``(E theta^k, E theta^j)``.
    cov : array_like (2p, 2p)
        Their joint covariance; nonsingular unless zero (a deterministic pair).
    divergence, tau : float
    epsabs : float
        Absolute accuracy asked for.
    order : int
        First Gauss-Legendre order per dimension (``p >= 2``).

    Returns
    -------
    LinkUpProbability

    Notes
    -----
    ``p = 1``: ``P = int_{-r}^{r} phi_k(x) [Phi((r - m(x))/s) - Phi((-r - m(x))/s)] dx``,
    ``r = sqrt(c)``, ``m(x), s`` the conditional mean and deviation of ``theta^j`` given
    ``theta^k = x``: one smooth integral, by QUADPACK with its error estimate.

    ``p = 2``: the same conditioning leaves a 3-D integral over the disc of ``theta^k`` and
    the first coordinate of ``theta^j``. In nested sine coordinates (``x_1 = r sin u_1``,
    ``x_2 = r cos u_1 sin u_2``, Jacobian ``r^2 cos^2 u_1 cos u_2``) the integrand is analytic
    on the box ``[-pi/2, pi/2]^3``, so tensor Gauss-Legendre converges geometrically; the
    order is doubled from ``order`` until two successive rules agree to ``epsabs`` and that
    difference (a bound on the error of the coarser, far above that of the finer rule) is
    reported. ``p > 2`` is not implemented (``success=False``).
    """
    m = np.atleast_1d(np.asarray(mean, dtype=float))
    S = np.asarray(cov, dtype=float)
    if m.ndim != 1 or m.size % 2 or S.shape != (m.size, m.size):
        raise ModelError(f"mean, cov: expected shapes (2p,) and (2p, 2p), got {m.shape} and {S.shape}")
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(S))):
        raise ModelError("mean, cov: expected finite entries")
    p = m.size // 2
    c = outage_threshold(divergence, tau)
    r = math.sqrt(c)
    scale = float(np.max(np.abs(S), initial=0.0))
    if scale == 0.0:
        up = float(np.sum(m[:p] ** 2) <= c and np.sum(m[p:] ** 2) <= c)
        return LinkUpProbability(up, 0.0, c, "deterministic", 0, 0)
    lam = np.linalg.eigvalsh(0.5 * (S + S.T))
    if lam.min() <= 1e-12 * lam.max():
        return LinkUpProbability(float("nan"), float("nan"), c, "none", 0, 0, success=False,
                                 message=f"singular joint covariance (eigenvalues {lam.min():.3g} .. "
                                         f"{lam.max():.3g}): not implemented")
    if p == 1:
        return _link_up_p1(m, S, r)
    if p == 2:
        return _link_up_gl(m, S, r, p, int(order), float(epsabs))
    return LinkUpProbability(float("nan"), float("nan"), c, "none", 0, 0, success=False,
                             message=f"link-up probability for p = {p} > 2 is not implemented")


def link_up(theta_k, theta_j, *, divergence, tau):
    """Sample indicator of a link up in both directions: ``|theta^k|^2 <= c`` and ``|theta^j|^2 <= c``."""
    c = outage_threshold(divergence, tau)
    tk, tj = np.asarray(theta_k, dtype=float), np.asarray(theta_j, dtype=float)
    return (np.sum(tk * tk, axis=-1) <= c) & (np.sum(tj * tj, axis=-1) <= c)


__all__ = ["PairLaw", "pair_law", "deviation_pair_cov", "received_power_factors", "pair_power_factor",
           "LinkUpProbability", "link_up_probability", "link_up", "MAX_ORDER"]
