"""Continuous-time mean field solution by decoupling (adaptive ODE integration).

This is the reference every other method is checked against, and the source of the
dense (any-time) gains that policies compile from.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .._ivp import integrate
from ..errors import SolverError
from ..model.timevar import breakpoints, frozen, is_time_varying
from . import _equations as eq

RTOL = 1e-11
_BLOWUP = 1e12


def _blowup_event(limit):
    """Stop when any component passes its limit (a scalar, or one limit per component)."""
    limit = np.asarray(limit, dtype=float)

    def event(t, y):
        return float(np.min(limit - np.abs(y)))

    event.terminal = True
    return event


@dataclass(frozen=True)
class DenseSolution:
    """Dense continuous-time solution of one concept.

    ``phi(t)``, ``K(t)`` (decoupling ``chi = K eta``), ``eta(t)`` and ``chi(t)`` accept a
    scalar or an array of times. Payoff parts: ``mean_part``, ``idiosyncratic`` (noise and
    initial spread), ``common`` (common-noise fluctuation of the mean under the
    measured-mean feedback). ``rtol``, ``atol_backward`` and ``atol_forward`` are the
    tolerances the two integrations ran at (DOP853 keeps each local error below
    ``atol + rtol |y|``).
    """

    concept: str
    backward: object
    forward: object
    n: int
    zeta0_det: float
    mean_part: float
    idiosyncratic: float
    common: float
    nfev: int
    rtol: float
    atol_backward: float
    atol_forward: float

    @property
    def J(self) -> float:
        return self.mean_part + self.idiosyncratic + self.common

    @staticmethod
    def _take(y, t, start, count, shape):
        """Components ``start:start + count`` of the dense values ``y`` at ``t``, shaped."""
        out = np.moveaxis(y[start:start + count], -1, 0).reshape((-1,) + shape)
        return out[0] if t.ndim == 0 else out

    def _unpack(self, sol, t, start, count, shape):
        t = np.asarray(t, dtype=float)
        return self._take(sol(np.atleast_1d(t)), t, start, count, shape)

    def phi(self, t):
        n = self.n
        return self._unpack(self.backward, t, 0, n * n, (n, n))

    def K(self, t):
        n = self.n
        return self._unpack(self.backward, t, n * n, n * n, (n, n))

    def eta(self, t):
        return self._unpack(self.forward, t, 0, self.n, (self.n,))

    def chi(self, t):
        t = np.asarray(t, dtype=float)
        return np.einsum("...ij,...j->...i", self.K(t), self.eta(t))

    def sample(self, t):
        """``(phi, K, eta, chi)`` at the times ``t``, the same values as the four methods, from
        one evaluation of each dense output."""
        n = self.n
        t = np.asarray(t, dtype=float)
        yb, yf = self.backward(np.atleast_1d(t)), self.forward(np.atleast_1d(t))
        phi, K = self._take(yb, t, 0, n * n, (n, n)), self._take(yb, t, n * n, n * n, (n, n))
        eta = self._take(yf, t, 0, n, (n,))
        return phi, K, eta, np.einsum("...ij,...j->...i", K, eta)


def _integrate(fun, t_span, y0, what, scale, limits=None, breaks=()):
    """DOP853 at ``rtol = RTOL``, ``atol = RTOL * scale``; a component past ``limits`` (default
    ``_BLOWUP * scale``) is a blow-up; restarted at the coefficients' ``breaks``."""
    limits = _BLOWUP * scale if limits is None else limits
    sol = integrate(fun, t_span, y0, what=what, method="DOP853", rtol=RTOL, atol=RTOL * scale, dense_output=True,
                    events=_blowup_event(limits), breakpoints=breaks)
    if sol.status == 1 or not sol.success or not np.all(np.isfinite(sol.y)):
        t_bad = sol.t[-1] if sol.t.size else t_span[0]
        why = "a component passed its bound" if sol.status == 1 else sol.message
        raise SolverError(
            f"{what} blew up near t={t_bad:.6g} ({why}): it has no solution on [0, T]; "
            f"shorten the horizon or weaken the mean field coupling"
        )
    return sol


def solve_dense(model, concept: str) -> DenseSolution:
    """Solve ``phi``, ``K`` backward, then ``eta`` and the payoff integrals forward.

    A time-varying model is read at the integrator's own times (:func:`frozen`), the
    integrations restarting at its breakpoints; a constant one is the model itself.
    """
    tv = is_time_varying(model)
    breaks = breakpoints(model)
    n, T = model.n, model.T
    mT = frozen(model, T)
    phiT = eq.riccati_terminal(mT)
    KT = eq.fb_terminal(mT, concept)

    def back(t, y):
        m_t = frozen(model, t)
        phi = y[: n * n].reshape(n, n)
        K = y[n * n:].reshape(n, n)
        return -np.concatenate([eq.riccati_rhs(m_t, phi).ravel(), eq.decoupling_rhs(m_t, concept, phi, K).ravel()])

    QQ = np.concatenate([(m.Q + m.Qbar).ravel() for m in _breakpoint_models(model)])
    scale_b = max(1.0, float(np.max(np.abs(np.concatenate([phiT.ravel(), KT.ravel(), QQ])))))
    bsol = _integrate(back, (T, 0.0), np.concatenate([phiT.ravel(), KT.ravel()]), f"{concept.upper()} Riccati equation",
                      scale_b, breaks=breaks)
    dense_b = bsol.sol

    I = np.eye(n)
    W_T = mT.Q_T + (I - mT.S_T).T @ mT.Qbar_T @ (I - mT.S_T)

    def running(m_t):
        """``(W_m fixed part, D0 D0', rho, G)`` at one time."""
        return (m_t.Q + (I - m_t.S).T @ m_t.Qbar @ (I - m_t.S), m_t.D0 @ m_t.D0.T, m_t.rho, m_t.G)

    fixed = None if tv else running(model)

    def fwd(t, y):
        m_t = frozen(model, t)
        Wm_fixed, DD0, rho, G = fixed if fixed is not None else running(m_t)
        yb = dense_b(t)
        phi = yb[: n * n].reshape(n, n)
        K = yb[n * n:].reshape(n, n)
        eta = y[:n]
        Pm = y[n + 2: n + 2 + n * n].reshape(n, n)
        chi = K @ eta
        F = m_t.A + m_t.Gamma - G @ (phi + K)
        deta = F @ eta
        didio = np.trace(rho @ phi)
        dzeta = eq.zeta_rate_mfg(m_t, phi, eta, chi) if concept == "mfg" else 0.0
        dPm = F @ Pm + Pm @ F.T + DD0
        PK = phi + K
        Wm = Wm_fixed + PK.T @ G @ PK
        dcommon = 0.5 * np.sum(Wm * Pm)
        return np.concatenate([deta, [didio, dzeta], dPm.ravel(), [dcommon]])

    y0 = np.concatenate([model.x0, [0.0, 0.0], np.zeros(n * n), [0.0]])
    scale_f = max(1.0, float(np.max(np.abs(model.x0))))
    # The forward system is linear in eta and cannot blow up in finite time; its bounds only
    # catch overflow, relative to each block's own scale: eta ~ |x0|, the payoff integrals
    # ~ |x0|^2 times the weights, the noise parts ~ the weights times the noise.
    weight = max(1.0, float(np.max(np.abs(np.concatenate([np.concatenate([(m.Q + m.Qbar).ravel(), m.G.ravel(),
                                                                           m.Gamma.ravel()])
                                                           for m in _breakpoint_models(model)])))))
    quadratic = scale_f * scale_f * weight
    if not np.isfinite(quadratic) or quadratic > 1e300:
        raise SolverError(f"{concept.upper()} mean equation: the payoff scale |x0|^2 x (largest weight) = {quadratic:.3g} "
                          f"is beyond double precision; rescale the state (x0 = {float(np.max(np.abs(model.x0))):.3g})")
    limits = np.full(y0.size, _BLOWUP * quadratic)
    limits[:n] = _BLOWUP * scale_f
    fsol = _integrate(fwd, (0.0, T), y0, f"{concept.upper()} mean equation", scale_f, limits, breaks=breaks)
    yT = fsol.y[:, -1]
    eta_T = yT[:n]
    Pm_T = yT[n + 2: n + 2 + n * n].reshape(n, n)
    phi0 = dense_b(0.0)[: n * n].reshape(n, n)
    K0 = dense_b(0.0)[n * n:].reshape(n, n)
    chi0 = K0 @ model.x0
    zeta0 = (eq.zeta_terminal_mfg(mT, eta_T) + yT[n + 1]) if concept == "mfg" else 0.0
    idio = 0.5 * np.sum(phi0 * model.Sigma0) + yT[n]
    common = yT[-1] + 0.5 * np.sum(W_T * Pm_T)
    mean_part = eq.mean_part_payoff(model, concept, phi0, chi0, zeta0)
    return DenseSolution(
        concept=concept, backward=dense_b, forward=fsol.sol, n=n, zeta0_det=float(zeta0),
        mean_part=float(mean_part), idiosyncratic=float(idio), common=float(common),
        nfev=int(bsol.nfev + fsol.nfev), rtol=RTOL, atol_backward=RTOL * scale_b, atol_forward=RTOL * scale_f,
    )


def _breakpoint_models(model):
    """The model at each breakpoint (its extreme values: coefficients are interpolated between)."""
    if not is_time_varying(model):
        return [model]
    return [model.frozen(float(t)) for t in np.union1d(model.breakpoints, [model.T])]


@lru_cache(maxsize=64)
def _cached(model_id, model, concept):
    return solve_dense(model, concept)


def dense(model, concept: str) -> DenseSolution:
    """Cached :func:`solve_dense` (models are immutable, so caching by identity is safe).

    Public callers use :func:`beamswarm.meanfield.decoupling_solution` (the same cache).
    """
    return _cached(id(model), model, concept)
