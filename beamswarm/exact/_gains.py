"""Fast evaluation of a policy's gains inside adaptive ODE right-hand sides.

An adaptive integrator asks for the gains at one time per call, thousands of times. The
mean field policies evaluate their gains through interpolants of other ODE solutions,
which costs a few hundred microseconds a call. Their gains are analytic in ``t`` (they
solve Riccati equations with constant coefficients), so a Chebyshev interpolant on
``[0, T]`` reproduces them to rounding error with a few dozen terms. The interpolant is
accepted only after it is checked against the policy at points between the nodes; a
policy whose gains are not smooth enough (piecewise-linear grids, step functions) falls
back to calling the policy directly.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

#: accepted interpolation error, relative to the largest gain of each kind
INTERP_RTOL = 1e-11
_DEGREES = (16, 32, 64, 128, 256, 512)


class GainEvaluator:
    """``(K, L, k)`` of an :class:`~beamswarm.policy.AffinePolicy` at one time.

    Parameters
    ----------
    policy : AffinePolicy
        The policy.
    T : float
        Horizon; the interpolant covers ``[0, T]``.

    Attributes
    ----------
    degree : int or None
        Degree of the accepted Chebyshev interpolant, None when the policy is called
        directly.
    max_error : float
        Largest relative interpolation error seen at the check points (0 when direct).
    """

    def __init__(self, policy, T: float):
        self.policy = policy
        self.T = float(T)
        m, n = policy.m, policy.n
        self._shapes = ((m, n), (m, n), (m,))
        self._sizes = (m * n, m * n, m)
        self.degree = None
        self.max_error = 0.0
        self._coef = None
        for deg in _DEGREES:
            j = np.arange(deg + 1)
            theta = np.pi * (j + 0.5) / (deg + 1)
            nodes = 0.5 * self.T * (1.0 + np.cos(theta))
            vals = self._flat(nodes)
            basis = np.cos(np.outer(j, theta))  # basis[k, j] = T_k(x_j)
            coef = (2.0 / (deg + 1)) * basis @ vals
            coef[0] *= 0.5
            check = np.linspace(0.0, self.T, 2 * deg + 3)
            exact = self._flat(check)
            approx = self._basis(check, deg) @ coef
            err = self._relative_error(approx, exact)
            if err <= INTERP_RTOL:
                self.degree, self.max_error, self._coef = deg, err, coef
                self._j = np.arange(deg + 1)
                break

    def _flat(self, t):
        K, L, k = self.policy.sample(t)
        return np.concatenate([K.reshape(t.size, -1), L.reshape(t.size, -1), k.reshape(t.size, -1)], axis=1)

    def _basis(self, t, deg):
        x = np.clip(2.0 * np.asarray(t, dtype=float) / self.T - 1.0, -1.0, 1.0)
        return np.cos(np.outer(np.arccos(x), np.arange(deg + 1)))

    def _relative_error(self, approx, exact):
        worst = 0.0
        start = 0
        for size in self._sizes:
            if size:
                a, e = approx[:, start:start + size], exact[:, start:start + size]
                scale = max(1.0, float(np.max(np.abs(e))))
                worst = max(worst, float(np.max(np.abs(a - e))) / scale)
            start += size
        return worst

    def __call__(self, t: float):
        """Gains at the scalar time ``t``: ``K`` (m, n), ``L`` (m, n), ``k`` (m,)."""
        if self._coef is None:
            K, L, k = self.policy.sample(np.array([t]))
            return np.array(K[0]), np.array(L[0]), np.array(k[0])
        x = min(1.0, max(-1.0, 2.0 * t / self.T - 1.0))
        flat = np.cos(self._j * np.arccos(x)) @ self._coef
        a, b, _ = self._sizes
        (sK, sL, sk) = self._shapes
        return flat[:a].reshape(sK), flat[a:a + b].reshape(sL), flat[a + b:].reshape(sk)


@lru_cache(maxsize=64)
def _cached(policy_id, policy, T):
    return GainEvaluator(policy, T)


def evaluator(policy, T: float) -> GainEvaluator:
    """Cached :class:`GainEvaluator` (policies are immutable; the cache keeps them alive)."""
    return _cached(id(policy), policy, float(T))
