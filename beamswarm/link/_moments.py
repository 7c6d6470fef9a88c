"""The exact law of per-replicate link estimators: what a valid test of them needs.

A Monte Carlo estimate of a per-agent metric is the replicate mean of ``V = (1/N) sum_k f(theta^k)``
(``f`` the squared tracking error, the power factor ``h``, the outage indicator, the bit-error
rate or the capacity), or of a pair average ``(2/(N(N-1))) sum_{k<j} f(theta^k, theta^j)``. The
agents' tracking errors are jointly Gaussian at every time (:func:`agents_law`), so the law of
``f`` of one agent is known and so are, for ``|theta|^2``, ``h`` and the outage indicator, the
covariances of two agents, which give the exact ``Var V``:

.. math::

    N^2 \\operatorname{Var} V = \\operatorname{Var} f_0 + (N-1)\\operatorname{Var} f_1
        + 2(N-1)\\operatorname{Cov}(f_0, f_1) + (N-1)(N-2)\\operatorname{Cov}(f_1, f_2)

(agent 0 may deviate; the others are exchangeable). The closed forms:

* ``Q = |theta|^2`` for ``theta ~ N(m, S)``: cumulants ``k_r = 2^{r-1}(r-1)! [tr S^r + r m'S^{r-1}m]``;
  ``Cov(|u|^2, |v|^2) = 2 tr(C C') + 4 m_u' C m_v`` with ``C = Cov(u, v)``;
* ``h = exp(-a|theta|^2)``, ``a = 2/div^2``: every moment ``E prod_i h_i^{w_i} = det(I + 2 A S)^{-1/2}
  exp(-m' A^{1/2}(I + 2A^{1/2} S A^{1/2})^{-1} A^{1/2} m)``, ``A = diag(a w_i)``, in logarithms
  (so that a power factor of 1e-36 and its fourth moment neither underflow nor cancel);
* the outage indicator: Bernoulli moments, and the joint probability of two agents from the
  link-up probability of the pair (:func:`beamswarm.link.link_up_probability`).

For the bit-error rate and the capacity (smooth bounded functions of ``h``) the moments of one
agent and the covariance of two come from tensor Gauss-Hermite quadrature on their joint law,
checked by doubling the nodes (where it does not converge ``Var V`` is estimated from the
replicates instead). Because quadrature cannot see the
rare events that carry a heavy tail, their shape is never taken as milder than that of ``h``
(bit-error rate) or ``h^2`` (capacity, ``~ snr h^2`` where ``h`` is small), whose moments are
exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..checks import UnitLaw
from ..errors import ModelError
from ..stats import normal_approximation_samples
from ._law import theta_law

#: Per-agent metrics whose per-replicate variance is exact (pairs of agents in closed form, or by
#: converged Gauss-Hermite quadrature for the bit-error rate and the capacity).
EXACT_VARIANCE = ("theta_sq", "power", "outage", "ber", "capacity")
#: Below this squared coefficient of variation the moments of ``h`` come from the delta method
#: (``h - E h ~ -E h a (Q - E Q)``): the raw-moment formulas would lose their digits to cancellation.
DELTA_CV2 = 1e-6
#: Gauss-Hermite nodes per dimension (doubled once to check convergence) and the agreement asked.
HERMITE_NODES = {1: 64, 2: 32, 3: 14, 4: 10}
HERMITE_RTOL = 0.05


class _Unresolved(Exception):
    """Gauss-Hermite quadrature did not converge (a function too sharp for the rule)."""


@dataclass(frozen=True)
class ReplicateLaw:
    """What is known of the law of one per-replicate link estimator at one time.

    Attributes
    ----------
    unit : UnitLaw
        Moments of one unit's value (an agent, or a pair) drawn uniformly.
    variance : float or None
        The exact ``Var V`` of the per-replicate average (None when it is not known in closed form).
    deterministic : bool
        The tracking errors have no randomness at this time (the estimator is a number).
    """

    unit: UnitLaw
    variance: float | None
    deterministic: bool


# --------------------------------------------------------------------------- joint laws
def agents_law(model, exact, agents, index=-1):
    """The joint Gaussian law of ``(theta^{k_1}, ..., theta^{k_m})`` of distinct agents at ``times[index]``.

    Agent 0 is ``x^0``; any other agent is ``xbar^{-0} + y^i`` with ``Cov(y^i, y^j) = -Y/(N-2)``
    (module :mod:`beamswarm.link._pair`). Returns ``(mean (m p,), cov (m p, m p))``.
    """
    agents = tuple(int(a) for a in agents)
    N = exact.n_agents
    others = [a for a in agents if a > 0]
    if len(set(agents)) != len(agents) or min(agents) < 0 or (not math.isinf(N) and len(others) > N - 1):
        raise ModelError(f"agents: expected distinct indices in 0 .. N-1 (N = {N:g}), got {agents!r}")
    n, C = model.n, np.asarray(model.C, dtype=float)
    mu, P, Y = exact.xi_mean[index], exact.xi_cov[index], exact.deviation_cov[index]
    pair_y = np.zeros_like(Y) if math.isinf(N) or len(others) < 2 else -Y / (N - 2)
    blk = lambda a: slice(0, n) if a == 0 else slice(n, 2 * n)  # noqa: E731
    m = len(agents)
    Sx = np.empty((m * n, m * n))
    for u, a in enumerate(agents):
        for v, b in enumerate(agents):
            B = P[blk(a), blk(b)]
            if a == b and a > 0:
                B = B + Y
            elif a != b and a > 0 and b > 0:
                B = B + pair_y
            Sx[u * n:(u + 1) * n, v * n:(v + 1) * n] = B
    Cm = np.kron(np.eye(m), C)
    mean = np.concatenate([C @ mu[blk(a)] for a in agents])
    cov = Cm @ Sx @ Cm.T
    return mean, 0.5 * (cov + cov.T)


def log_exp_moment(mean, cov, weights, a) -> float:
    """``log E exp(-a sum_i w_i |theta_i|^2)`` for the stacked Gaussian ``(theta_1, ..., theta_m)``."""
    mean = np.asarray(mean, dtype=float)
    w = np.asarray(weights, dtype=float)
    p = mean.size // w.size
    r = np.sqrt(np.repeat(a * w, p))
    M = np.eye(mean.size) + 2.0 * (r[:, None] * np.asarray(cov, dtype=float) * r[None, :])
    L = np.linalg.cholesky(M)
    y = np.linalg.solve(L, r * mean)
    return float(-np.sum(np.log(np.diag(L))) - y @ y)


# --------------------------------------------------------------------------- moments of one unit
def _quadratic_moments(m, S):
    """Mean and central moments 2-4 of ``|theta|^2``, ``theta ~ N(m, S)``."""
    S2 = S @ S
    k2 = 2.0 * np.trace(S2) + 4.0 * m @ S @ m
    k3 = 8.0 * np.trace(S2 @ S) + 24.0 * m @ S2 @ m
    k4 = 48.0 * np.trace(S2 @ S2) + 192.0 * m @ S2 @ S @ m
    return float(np.trace(S) + m @ m), (float(k2), float(k3), float(k4 + 3.0 * k2 * k2))


def _exponential_moments(m, S, a, weights):
    """Mean and central moments 2-4 of ``f = exp(-a sum_i w_i |theta_i|^2)`` (the power factor, ``h^2``,
    the round-trip factor), from ``E f^r`` in logarithms; the delta method where ``Var f`` is tiny."""
    w = np.asarray(weights, dtype=float)
    L = [log_exp_moment(m, S, r * w, a) for r in (1, 2, 3, 4)]
    mu = math.exp(L[0])
    e = [math.expm1(L[r - 1] - r * L[0]) for r in (2, 3, 4)]       # E f^r / mu^r - 1
    if e[0] >= DELTA_CV2:
        rel = (e[0], e[1] - 3.0 * e[0], e[2] - 4.0 * e[1] + 6.0 * e[0])
        return mu, tuple(mu ** (r + 2) * v for r, v in enumerate(rel))
    # f - mu ~ -mu a (sum_i w_i |theta_i|^2 - E ...): the cumulants of a quadratic form with weights w
    p = m.size // w.size
    D = np.repeat(w, p)
    Sw = np.sqrt(D)[:, None] * S * np.sqrt(D)[None, :]
    _, (c2, c3, c4) = _quadratic_moments(np.sqrt(D) * m, Sw)
    return mu, ((mu * a) ** 2 * c2, -((mu * a) ** 3) * c3, (mu * a) ** 4 * c4)


def _bernoulli_moments(p):
    q = 1.0 - p
    v = p * q
    return p, (v, v * (q - p), v * (1.0 - 3.0 * v))


def _hermite_rule(m, S, n):
    """Tensor Gauss-Hermite nodes ``theta (dim, n^d)`` and weights of ``N(m, S)`` on its range (``d`` its rank)."""
    lam, V = np.linalg.eigh(S)
    keep = lam > 1e-13 * max(float(lam.max(initial=0.0)), 1e-300)
    F = V[:, keep] * np.sqrt(lam[keep])
    d = int(keep.sum())
    x, w = np.polynomial.hermite_e.hermegauss(n)
    w = w / math.sqrt(2.0 * math.pi)
    Z = np.stack([z.ravel() for z in np.meshgrid(*([x] * d), indexing="ij")]) if d else np.zeros((0, 1))
    W = np.prod(np.stack([z.ravel() for z in np.meshgrid(*([w] * d), indexing="ij")]), axis=0) if d else np.ones(1)
    return m[:, None] + F @ Z, W


def _rank(S) -> int:
    lam = np.linalg.eigvalsh(S)
    return int(np.sum(lam > 1e-13 * max(float(lam.max(initial=0.0)), 1e-300)))


def _converged(coarse, fine) -> bool:
    """Two rules agree on the variance (relative) and on the standardized shape (absolute past 1)."""
    (c2, c3, c4), (f2, f3, f4) = coarse, fine
    if not (c2 > 0 and f2 > 0):
        return c2 == f2
    shape_c, shape_f = (c3 / c2 ** 1.5, c4 / c2 ** 2), (f3 / f2 ** 1.5, f4 / f2 ** 2)
    return abs(c2 - f2) <= HERMITE_RTOL * f2 and all(abs(x - y) <= HERMITE_RTOL * max(1.0, abs(y))
                                                      for x, y in zip(shape_c, shape_f))


def _hermite_moments(g, m, S, a):
    """Mean and central moments 2-4 of ``g(h)``, ``h = exp(-a|theta|^2)``, by tensor Gauss-Hermite
    quadrature on ``theta ~ N(m, S)``; raises :class:`_Unresolved` when doubling the nodes changes
    them by more than :data:`HERMITE_RTOL` (a function too sharp for the rule)."""
    d = _rank(S)
    if d == 0:
        return float(g(math.exp(-a * float(m @ m)))), (0.0, 0.0, 0.0)
    if d not in HERMITE_NODES:
        raise _Unresolved(f"theta of rank {d}")

    def rule(n):
        th, W = _hermite_rule(m, S, n)
        vals = g(np.exp(-a * np.sum(th * th, axis=0)))
        mu = float(W @ vals)
        c = vals - mu
        return mu, tuple(float(W @ c ** r) for r in (2, 3, 4))

    (_, coarse), (mu, fine) = rule(HERMITE_NODES[d]), rule(2 * HERMITE_NODES[d])
    if not _converged(coarse, fine):
        raise _Unresolved("Gauss-Hermite moments did not converge")
    return mu, fine


def _hermite_covariance(g, m2, S2, a):
    """``Cov(g(h^k), g(h^j))`` of two agents with the joint law ``N(m2, S2)`` (``2p``-vector), by
    tensor Gauss-Hermite quadrature, the same doubling check."""
    d = _rank(S2)
    p = m2.size // 2
    if d == 0:
        return 0.0
    if d not in HERMITE_NODES:
        raise _Unresolved(f"pair of rank {d}")

    def rule(n):
        th, W = _hermite_rule(m2, S2, n)
        fu = g(np.exp(-a * np.sum(th[:p] ** 2, axis=0)))
        fv = g(np.exp(-a * np.sum(th[p:] ** 2, axis=0)))
        cu, cv = fu - W @ fu, fv - W @ fv
        return float(W @ (cu * cv)), float(W @ (cu * cu))

    (c, vc), (f, vf) = rule(HERMITE_NODES[d]), rule(2 * HERMITE_NODES[d])
    if abs(c - f) > HERMITE_RTOL * max(abs(f), 1e-3 * vf) or abs(vc - vf) > HERMITE_RTOL * vf:
        raise _Unresolved("Gauss-Hermite covariance did not converge")
    return f


def _mixture(components):
    """Mean and central moments 2-4 of a mixture ``[(weight, mean, (m2, m3, m4)), ...]``."""
    mu = sum(w * c for w, c, _ in components)
    out = [0.0, 0.0, 0.0]
    for w, c, (m2, m3, m4) in components:
        d = c - mu
        out[0] += w * (m2 + d * d)
        out[1] += w * (m3 + 3 * d * m2 + d ** 3)
        out[2] += w * (m4 + 4 * d * m3 + 6 * d * d * m2 + d ** 4)
    return mu, tuple(out)


# --------------------------------------------------------------------------- the estimators
def replicate_law(model, exact, metric, *, index=-1, tau=None, snr=None) -> ReplicateLaw:
    """The law of the per-replicate estimator of ``metric`` at ``exact.times[index]``.

    Parameters
    ----------
    model : LQModel
    exact : ExactCost
        Exact moments at the run's ``dt`` (complete graph).
    metric : str
        ``"theta_sq"``, ``"power"``, ``"outage"``, ``"ber"``, ``"capacity"`` (per agent),
        ``"link_up"`` or ``"pair_power"`` (per pair).
    tau, snr : float
        The outage threshold (outage, link-up) and the linear SNR (BER, capacity).
    """
    from ._metrics import outage_probability
    from ._pair import link_up_probability
    from ._transmission import ook_bit_error_rate, shannon_capacity

    law = theta_law(model, exact)
    N = exact.n_agents
    a = model.power_rate
    comps = law.components(index)
    same = law.exchangeable(index)
    deterministic = all(not np.any(S) for _, _, S in comps)
    kinds = [(1.0, 0)] if same else [(w, 0 if k == 0 else 1) for k, (w, _, _) in enumerate(comps)]

    def single(agent):
        mean, cov = agents_law(model, exact, (agent,), index)
        return mean, cov

    def per_agent(moments):
        return _mixture([(w, *moments(*single(ag))) for w, ag in kinds])

    if metric in ("link_up", "pair_power"):
        if math.isinf(N):
            raise ModelError(f"{metric}: pairs need a finite N")
        pairs = [(1.0, (0, 1))] if (same or N < 3) else [(2.0 / N, (0, 1)), (1.0 - 2.0 / N, (1, 2))]
        comp = []
        for w, ag in pairs:
            m2, S2 = agents_law(model, exact, ag, index)
            if metric == "link_up":
                up = link_up_probability(m2, S2, divergence=model.divergence, tau=tau)
                comp.append((w, *_bernoulli_moments(up.probability)))
            else:
                comp.append((w, *_exponential_moments(m2, S2, a, (1.0, 1.0))))
        mu, (m2_, m3_, m4_) = _mixture(comp)
        units = int(N * (N - 1) // 2)
        return ReplicateLaw(UnitLaw.from_central_moments(m2_, m3_, m4_, units=units, source="exact pair law"),
                            None, deterministic)

    if metric == "theta_sq":
        moments = _quadratic_moments
    elif metric == "power":
        moments = lambda m, S: _exponential_moments(m, S, a, (1.0,))  # noqa: E731
    elif metric == "outage":
        def moments(m, S):
            return _bernoulli_moments(outage_probability(m, S, divergence=model.divergence, tau=tau).probability)
    elif metric in ("ber", "capacity"):
        g = (lambda h: ook_bit_error_rate(h, snr)) if metric == "ber" else (lambda h: shannon_capacity(h, snr))
        guard_w = (1.0,) if metric == "ber" else (2.0,)
        _, gm = per_agent(lambda m, S: _exponential_moments(m, S, a, guard_w))
        guard = UnitLaw.from_central_moments(*gm, units=int(N) if not math.isinf(N) else 1,
                                             source="exact law of h" + ("^2" if guard_w[0] == 2 else ""))

        def moments(m, S):
            return _hermite_moments(g, m, S, a)

        try:
            mu, (m2, m3, m4) = per_agent(moments)
            variance = None if deterministic or math.isinf(N) else _replicate_variance(
                model, exact, metric, index, a, tau, same, m2, moments, g)
        except _Unresolved:
            return ReplicateLaw(guard, None, deterministic)
        own = UnitLaw.from_central_moments(m2, m3, m4, units=guard.units, source="Gauss-Hermite on the law of theta")
        return ReplicateLaw(_more_demanding(own, guard), 0.0 if deterministic else variance, deterministic)
    else:
        raise ModelError(f"metric: expected one of theta_sq, power, outage, ber, capacity, link_up, pair_power, "
                         f"got {metric!r}")
    mu, (m2, m3, m4) = per_agent(moments)
    unit = UnitLaw.from_central_moments(m2, m3, m4, units=int(N) if not math.isinf(N) else 1,
                                        source="exact Gaussian law")
    if deterministic or math.isinf(N):
        return ReplicateLaw(unit, 0.0 if deterministic else None, deterministic)
    return ReplicateLaw(unit, _replicate_variance(model, exact, metric, index, a, tau, same, m2, moments),
                        deterministic)


def _more_demanding(own: UnitLaw, guard: UnitLaw) -> UnitLaw:
    """``own`` with the skewness and kurtosis of whichever of the two needs more samples (at a
    typical level; the ranking does not depend on it for these shapes)."""
    need = lambda u: normal_approximation_samples(u.skewness, u.excess_kurtosis, level=1e-3,  # noqa: E731
                                                  studentized=True)
    if need(guard) > need(own):
        return UnitLaw(variance=own.variance, skewness=guard.skewness, excess_kurtosis=guard.excess_kurtosis,
                       units=own.units, source=f"{guard.source} (more demanding than {own.source})")
    return own


def _covariance(model, exact, metric, pair, index, a, tau, moments, g=None):
    """``Cov(f(theta^k), f(theta^j))`` of two distinct agents."""
    from ._pair import link_up_probability

    m2, S2 = agents_law(model, exact, pair, index)
    if g is not None:
        return _hermite_covariance(g, m2, S2, a)
    p = m2.size // 2
    mu_u, mu_v, S_u, S_v = m2[:p], m2[p:], S2[:p, :p], S2[p:, p:]
    if metric == "theta_sq":
        Cuv = S2[:p, p:]
        return float(2.0 * np.sum(Cuv * Cuv) + 4.0 * mu_u @ Cuv @ mu_v)
    if metric == "power":
        lu, lv = log_exp_moment(mu_u, S_u, (1.0,), a), log_exp_moment(mu_v, S_v, (1.0,), a)
        luv = log_exp_moment(m2, S2, (1.0, 1.0), a)
        return float(math.exp(lu + lv) * math.expm1(luv - lu - lv))
    up = link_up_probability(m2, S2, divergence=model.divergence, tau=tau)
    pu, pv = moments(mu_u, S_u)[0], moments(mu_v, S_v)[0]
    return float(up.probability - (1.0 - pu) * (1.0 - pv))


def _replicate_variance(model, exact, metric, index, a, tau, same, var_f, moments, g=None):
    """The exact ``Var V`` of the per-agent average (module docstring)."""
    N = int(exact.n_agents)
    cov = lambda pair: _covariance(model, exact, metric, pair, index, a, tau, moments, g)  # noqa: E731
    if same:
        return var_f / N + (1.0 - 1.0 / N) * cov((0, 1))
    v0 = moments(*agents_law(model, exact, (0,), index))[1][0]
    v1 = moments(*agents_law(model, exact, (1,), index))[1][0]
    total = v0 + (N - 1) * v1 + 2 * (N - 1) * cov((0, 1))
    if N >= 3:
        total += (N - 1) * (N - 2) * cov((1, 2))
    return total / N ** 2


__all__ = ["ReplicateLaw", "replicate_law", "agents_law", "log_exp_moment", "EXACT_VARIANCE"]
