"""The coupled system of agent 0 and the mean of the others, shared by all exact solvers.

With agent 0 on a deviator policy and agents ``1..N-1`` on the population policy, write
``m = xbar^{-0}`` for the others' mean, ``y^i = x^i - m`` (i >= 1) for their deviations and
``eps = 1/(N-1)``. Then ``xbar^{-i} = m + eps (x^0 - m) - eps y^i`` and

.. math::

    d\\xi = (\\mathcal A(t)\\xi + b(t))dt + \\text{noise}(\\Sigma_w),\\qquad
    \\xi = (x^0, m),\\qquad
    \\mathcal A = \\begin{pmatrix} A - BK_0 & \\Gamma - BL_0 \\\\
                 \\epsilon\\bar\\Gamma & \\bar A + (1-\\epsilon)\\bar\\Gamma\\end{pmatrix},

    dy^i = (\\bar A - \\epsilon\\bar\\Gamma) y^i dt + D(dW^i - d\\bar W), \\qquad
    \\bar A = A - BK,\\ \\bar\\Gamma = \\Gamma - BL,

with ``b = (-B k_0, -B k)``, ``Sigma_w = [[DD' + D0D0', D0D0'], [D0D0', eps DD' + D0D0']]``
and deviation noise ``(1 - eps) DD'``. ``y^i`` is independent of ``xi`` (zero initial
cross-covariance, uncorrelated noise, decoupled drift). ``N = inf`` is allowed (``eps = 0``).
See docs/finite_n.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ModelError
from ..model.timevar import frozen


def agent_fractions(n_agents) -> tuple[float, float, float]:
    """``(N, eps, w0)`` with ``eps = 1/(N-1)`` and ``w0 = 1/N``; ``N`` may be ``inf``."""
    try:
        N = float(n_agents)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"n_agents: expected a number of agents >= 2 (or inf), got {n_agents!r}") from exc
    if math.isinf(N) and N > 0:
        return N, 0.0, 0.0
    if not math.isfinite(N) or N < 2 or not N.is_integer():
        raise ModelError(f"n_agents: expected an integer number of agents >= 2 (or inf), got {n_agents!r}")
    return N, 1.0 / (N - 1.0), 1.0 / N


def pair_weight(Q, Qbar, S) -> np.ndarray:
    """Weight ``W`` of ``z = (x, xbar)`` with ``x'Qx + (x - S xbar)'Qbar(x - S xbar) = z'Wz``."""
    return np.block([[Q + Qbar, -Qbar @ S], [-S.T @ Qbar, S.T @ Qbar @ S]])


@dataclass(frozen=True)
class Coupled:
    """N-dependent constant blocks of the coupled system (all of size ``n`` or ``2n``)."""

    n: int
    N: float
    eps: float
    w0: float
    W: np.ndarray        # running weight of (x, xbar)
    W_T: np.ndarray      # terminal weight of (x, xbar)
    Sigma_w: np.ndarray  # noise covariance rate of xi = (x^0, m)
    sigma_y: np.ndarray  # noise covariance rate of a deviation y^i
    M_xi: np.ndarray     # (x^i, xbar^{-i}) = M_xi xi + M_y y^i
    M_y: np.ndarray
    M_bar: np.ndarray    # full empirical mean xbar = M_bar xi
    mu0: np.ndarray      # E xi_0
    P0: np.ndarray       # Cov xi_0
    Y0: np.ndarray       # Cov y_0

    @classmethod
    def build(cls, model, n_agents) -> "Coupled":
        """The blocks of ``model``; for a time-varying model the running ones (``W, Sigma_w,
        sigma_y``) at ``t = 0`` (:meth:`at` gives them at another time), ``W_T`` at ``T``."""
        N, eps, w0 = agent_fractions(n_agents)
        mT = frozen(model, model.T)
        model = frozen(model, 0.0)
        n = model.n
        I, Z = np.eye(n), np.zeros((n, n))
        DD = model.D @ model.D.T
        C0 = model.D0 @ model.D0.T
        return cls(
            n=n, N=N, eps=eps, w0=w0,
            W=pair_weight(model.Q, model.Qbar, model.S),
            W_T=pair_weight(mT.Q_T, mT.Qbar_T, mT.S_T),
            Sigma_w=np.block([[DD + C0, C0], [C0, eps * DD + C0]]),
            sigma_y=(1.0 - eps) * DD,
            M_xi=np.block([[Z, I], [eps * I, (1.0 - eps) * I]]),
            M_y=np.vstack([I, -eps * I]),
            M_bar=np.hstack([w0 * I, (1.0 - w0) * I]),
            mu0=np.concatenate([model.x0, model.x0]),
            P0=np.block([[model.Sigma0, Z], [Z, eps * model.Sigma0]]),
            Y0=(1.0 - eps) * model.Sigma0,
        )

    def at(self, model_t) -> "Coupled":
        """These blocks with the running ones from ``model_t``, the model frozen at one time."""
        DD = model_t.D @ model_t.D.T
        C0 = model_t.D0 @ model_t.D0.T
        eps = self.eps
        return replace(self, W=pair_weight(model_t.Q, model_t.Qbar, model_t.S),
                       Sigma_w=np.block([[DD + C0, C0], [C0, eps * DD + C0]]), sigma_y=(1.0 - eps) * DD)

    def others_drift(self, model, K, L):
        """``(Abar, Gbar, A_y)`` of the population policy's gains at one time."""
        Abar = model.A - model.B @ K
        Gbar = model.Gamma - model.B @ L
        return Abar, Gbar, Abar - self.eps * Gbar

    def drift(self, model, K, L, k, K0, L0, k0):
        """``(calA, b, A_y)`` at one time: population gains ``(K, L, k)``, deviator ``(K0, L0, k0)``."""
        Abar, Gbar, A_y = self.others_drift(model, K, L)
        eps = self.eps
        calA = np.block([
            [model.A - model.B @ K0, model.Gamma - model.B @ L0],
            [eps * Gbar, Abar + (1.0 - eps) * Gbar],
        ])
        b = -np.concatenate([model.B @ k0, model.B @ k])
        return calA, b, A_y

    def open_drift(self, model, K, L, k):
        """Agent 0 uncontrolled: ``(calA, b)`` with ``d xi = (calA xi + calB u^0 + b) dt``."""
        Abar, Gbar, _ = self.others_drift(model, K, L)
        eps = self.eps
        calA = np.block([[model.A, model.Gamma], [eps * Gbar, Abar + (1.0 - eps) * Gbar]])
        b = np.concatenate([np.zeros(self.n), -model.B @ k])
        return calA, b

    def calB(self, model) -> np.ndarray:
        return np.vstack([model.B, np.zeros_like(model.B)])
